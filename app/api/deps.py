"""Request dependencies: the services, the signed-in user and role checks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import OAuth2PasswordBearer

from app.auth import Principal, Tickets, TokenError, Tokens, role_at_least
from app.services.control import ControlService
from app.services.health import Health
from app.services.hub import TelemetryHub
from app.services.models import ModelService
from app.services.presets import PresetService
from app.services.replay import ReplayService
from app.services.runs import RunService
from app.services.users import UserService
from app.settings import Settings

oauth2 = OAuth2PasswordBearer(tokenUrl="/api/auth/token")


@dataclass
class Services:
    settings: Settings
    tokens: Tokens
    users: UserService
    presets: PresetService
    control: ControlService
    runs: RunService
    hub: TelemetryHub
    health: Health
    tickets: Tickets
    models: ModelService  # the twin's: stored plant models and their fits
    replays: ReplayService  # the twin's: a run's counterfactual replay and its twin


def services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(services)]


def _unauthorised(reason: str) -> HTTPException:
    return HTTPException(status.HTTP_401_UNAUTHORIZED, reason, headers={"WWW-Authenticate": "Bearer"})


def claimed_principal(svc: Services, token: str, scope: str | None = None) -> Principal:
    """The user and role the token claims, from its signature and expiry alone: no database read."""
    try:
        return svc.tokens.verify(token, scope)
    except TokenError:
        raise _unauthorised("invalid or expired token") from None


def principal_from_token(svc: Services, token: str, scope: str | None = None) -> Principal:
    """The token's user as the database has it now: the same user (id and name) with the same token
    version, so that a removed user, a password or role change and "sign out everywhere" end its tokens."""
    claimed = claimed_principal(svc, token, scope)
    now = svc.users.by_id(claimed.user_id)
    problem = session_ended(claimed, now)
    if problem is not None or now is None:
        raise _unauthorised(problem or "user removed")
    return Principal(now.username, now.role, claimed.expires_at, now.user_id, now.token_version)


def session_ended(claimed: Principal, now: Principal | None) -> str | None:
    """Why a session of `claimed` has ended, given its user as the database has it now; None: it has not."""
    if now is None or now.username != claimed.username:
        return "user removed"
    if now.token_version != claimed.token_version:
        if now.role != claimed.role:
            return f"role changed to {now.role}; sign in again"
        return "signed out (new password, or signed out everywhere); sign in again"
    return None


def current_user(request: Request, svc: ServicesDep, token: Annotated[str, Depends(oauth2)]) -> Principal:
    user = principal_from_token(svc, token)
    request.state.principal = user  # for the audit row of a request refused after this point
    return user


# async, as is everything the e-stop depends on: FastAPI runs a sync dependency in its threadpool, and the
# e-stop must not queue behind requests that hold it
async def claimed_user(request: Request, token: Annotated[str, Depends(oauth2)]) -> Principal:
    user = claimed_principal(services(request), token)
    request.state.principal = user
    return user


async def claimed_viewer(user: Annotated[Principal, Depends(claimed_user)]) -> Principal:
    _check_role(user, "viewer")
    return user


def _check_role(user: Principal, role: str) -> None:
    if not role_at_least(user.role, role):
        raise HTTPException(status.HTTP_403_FORBIDDEN, f"needs the {role} role; {user.username} is {user.role}")


def require(role: str) -> Callable[[Principal], Principal]:
    def check(user: Annotated[Principal, Depends(current_user)]) -> Principal:
        _check_role(user, role)
        return user

    return check


Viewer = Annotated[Principal, Depends(require("viewer"))]
Operator = Annotated[Principal, Depends(require("operator"))]
Admin = Annotated[Principal, Depends(require("admin"))]
# for the e-stop: a valid signature and a viewer-or-better role claim suffice, so that pressing STOP waits on
# no database. A token of a user removed since stays able to stop the arm until it expires: stopping is safe.
ClaimedViewer = Annotated[Principal, Depends(claimed_viewer)]


async def _services_now(request: Request) -> Services:
    return request.app.state.services


AsyncServicesDep = Annotated[Services, Depends(_services_now)]
