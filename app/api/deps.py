"""Request dependencies: the services, the signed-in user and role checks."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import OAuth2PasswordBearer

from app.auth import Principal, TokenError, Tokens, role_at_least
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


def services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(services)]


def principal_from_token(svc: Services, token: str) -> Principal:
    try:
        claimed = svc.tokens.verify(token)
    except TokenError:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "invalid or expired token", headers={"WWW-Authenticate": "Bearer"}
        ) from None
    user = svc.users.lookup(claimed.username)
    if user is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "user no longer exists", headers={"WWW-Authenticate": "Bearer"}
        )
    return user


def current_user(svc: ServicesDep, token: Annotated[str, Depends(oauth2)]) -> Principal:
    return principal_from_token(svc, token)


def require(role: str) -> Callable[[Principal], Principal]:
    def check(user: Annotated[Principal, Depends(current_user)]) -> Principal:
        if not role_at_least(user.role, role):
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"needs the {role} role; {user.username} is {user.role}")
        return user

    return check


Viewer = Annotated[Principal, Depends(require("viewer"))]
Operator = Annotated[Principal, Depends(require("operator"))]
Admin = Annotated[Principal, Depends(require("admin"))]


async def _services_now(request: Request) -> Services:
    return request.app.state.services


async def claimed_user(
    svc: Annotated[Services, Depends(_services_now)], token: Annotated[str, Depends(oauth2)]
) -> Principal:
    """The signed-in user from the token's signature and role claim alone: no database, no worker thread
    (the e-stop must not wait for either)."""
    try:
        return svc.tokens.verify(token)
    except TokenError:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "invalid or expired token", headers={"WWW-Authenticate": "Bearer"}
        ) from None


ClaimedViewer = Annotated[Principal, Depends(claimed_user)]
AsyncServicesDep = Annotated[Services, Depends(_services_now)]
