"""Sign-in, users and the audit log at the API."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import Field

from app.schemas.common import Out, UserName, _In

Role = Literal["viewer", "operator", "admin"]
AuditOutcome = Literal["applied", "refused", "invalid", "denied", "throttled", "error"]


class TokenOut(Out):
    access_token: str
    token_type: str = "bearer"
    role: Role
    username: str


class MeOut(Out):
    username: str
    role: Role


class TicketOut(Out):
    ticket: str
    expires_in_s: float


Password = Annotated[str, Field(min_length=8, max_length=256)]


class UserIn(_In):
    username: UserName
    password: Password
    role: Role


class UserPatch(_In):
    role: Role | None = None
    password: Password | None = None


class UserOut(Out):
    id: int
    username: str
    role: Role
    created_at: datetime


class AuditOut(Out):
    id: int
    at: datetime
    actor: str
    action: str
    request: dict[str, Any]
    outcome: str
    detail: str | None
