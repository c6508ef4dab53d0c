"""Users, sign-in, the first admin, and the token-signing secret."""

from __future__ import annotations

import secrets
import threading
import time
from collections import defaultdict, deque
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import ROLES, Principal, hash_password, verify_password
from app.db import models as m
from app.services.errors import Conflict, Invalid, NotFound
from pamcore.controllers.gains import GainChanges

FAILED_SIGN_INS_PER_MINUTE = 10


class SignInThrottled(RuntimeError):
    pass


class UserService:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions
        self._failures: dict[str, deque[float]] = defaultdict(deque)
        self._lock = threading.Lock()

    def add(self, username: str, password: str, role: str) -> dict[str, Any]:
        if role not in ROLES:
            raise Invalid("role", f"must be one of {ROLES}")
        with self.sessions.begin() as session:
            if session.scalar(select(m.User).where(m.User.username == username)) is not None:
                raise Conflict(f"user {username!r} exists")
            user = m.User(username=username, password_hash=hash_password(password), role=role)
            session.add(user)
            session.flush()
            return self._out(user)

    def all(self) -> list[dict[str, Any]]:
        with self.sessions() as session:
            return [self._out(u) for u in session.scalars(select(m.User).order_by(m.User.id))]

    def delete(self, username: str, by: Principal) -> None:
        if username == by.username:
            raise Conflict("an admin cannot delete their own account")
        with self.sessions.begin() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is None:
                raise NotFound(f"user {username!r}")
            session.delete(user)

    def authenticate(self, username: str, password: str) -> Principal | None:
        with self._lock:
            window = self._failures[username]
            now = time.monotonic()
            while window and now - window[0] > 60.0:
                window.popleft()
            if len(window) >= FAILED_SIGN_INS_PER_MINUTE:
                raise SignInThrottled(f"too many failed sign-ins for {username!r}; wait a minute")
        with self.sessions() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            ok = user is not None and verify_password(password, user.password_hash)
            principal = Principal(user.username, user.role) if ok and user is not None else None
        if principal is None:
            with self._lock:
                self._failures[username].append(time.monotonic())
        return principal

    def lookup(self, username: str) -> Principal | None:
        with self.sessions() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            return Principal(user.username, user.role) if user is not None else None

    def ensure_admin(self, password: str | None) -> str | None:
        """On first start: create `admin`. Returns the generated password when none was given."""
        with self.sessions() as session:
            if (session.scalar(select(func.count()).select_from(m.User)) or 0) > 0:
                return None
        generated = None
        if not password:
            password = generated = secrets.token_urlsafe(12)
        self.add("admin", password, "admin")
        return generated

    def secret(self, configured: str | None) -> str:
        if configured:
            return configured
        with self.sessions.begin() as session:
            row = session.get(m.Secret, "token_key")
            if row is None:
                row = m.Secret(name="token_key", value=secrets.token_urlsafe(48))
                session.add(row)
            return row.value

    @staticmethod
    def _out(user: m.User) -> dict[str, Any]:
        return {"id": user.id, "username": user.username, "role": user.role, "created_at": user.created_at}


def audit_log(sessions: sessionmaker[Session], limit: int, offset: int) -> list[dict[str, Any]]:
    """The newest commands first, each with who, what and how it ended."""
    with sessions() as session:
        rows = session.scalars(select(m.AuditEntry).order_by(m.AuditEntry.id.desc()).limit(limit).offset(offset))
        return [
            {
                "id": a.id,
                "at": a.at,
                "actor": a.actor,
                "action": a.action,
                "request": a.request,
                "outcome": a.outcome,
                "detail": a.detail,
            }
            for a in rows
        ]


class PresetService:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def save(self, user: Principal, name: str, controller: str, gains: GainChanges) -> dict[str, Any]:
        from app.services.control import check_gains

        check_gains(controller, gains)
        stored = dict(gains)
        with self.sessions.begin() as session:
            preset = session.scalar(select(m.Preset).where(m.Preset.name == name))
            if preset is None:
                preset = m.Preset(name=name, controller=controller, gains=stored, created_by=user.username)
                session.add(preset)
            else:
                preset.controller, preset.gains, preset.created_by = controller, stored, user.username
            session.flush()
            return self._out(preset)

    def all(self) -> list[dict[str, Any]]:
        with self.sessions() as session:
            return [self._out(p) for p in session.scalars(select(m.Preset).order_by(m.Preset.name))]

    def get(self, preset_id: int) -> dict[str, Any]:
        with self.sessions() as session:
            preset = session.get(m.Preset, preset_id)
            if preset is None:
                raise NotFound(f"preset {preset_id}")
            return self._out(preset)

    def delete(self, preset_id: int) -> None:
        with self.sessions.begin() as session:
            preset = session.get(m.Preset, preset_id)
            if preset is None:
                raise NotFound(f"preset {preset_id}")
            session.delete(preset)

    @staticmethod
    def _out(p: m.Preset) -> dict[str, Any]:
        return {
            "id": p.id,
            "name": p.name,
            "controller": p.controller,
            "gains": p.gains,
            "created_by": p.created_by,
            "created_at": p.created_at,
        }
