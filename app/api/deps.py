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
from app.services.runs import RunService
from app.services.users import PresetService, UserService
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
    """The token's user as the database has it now: removed users are refused, a changed role applies at once."""
    claimed = claimed_principal(svc, token, scope)
    user = svc.users.lookup(claimed.username)
    if user is None:
        raise _unauthorised("user no longer exists")
    return Principal(user.username, user.role, claimed.expires_at)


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
