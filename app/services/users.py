"""Users, sign-in, the first admin, and the token-signing secret."""

from __future__ import annotations

import math
import os
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import ROLES, Principal, check_password, hash_password, spend_equal_work
from app.db import models as m
from app.services import audit
from app.services.errors import Conflict, Invalid, NotFound
from pamcore.controllers.gains import GainChanges

# sign-in throttling, per (client address, user name): a few free tries, then a back-off that doubles
FREE_FAILURES = 5
FIRST_BACKOFF_S = 1.0
MAX_BACKOFF_S = 300.0
FORGET_AFTER_S = 3600.0
MAX_TRACKED = 10_000  # pairs remembered; the least recently failed is forgotten first
MIN_SECRET_CHARS = 32


class SignInThrottled(RuntimeError):
    def __init__(self, retry_after_s: float) -> None:
        wait = math.ceil(retry_after_s)
        super().__init__(f"too many failed sign-ins from this address for this user; retry in {wait} s")
        self.retry_after_s = retry_after_s


@dataclass
class _Failures:
    count: int = 0
    blocked_until: float = 0.0
    last: float = 0.0


class SignInThrottle:
    """Growing back-off per (client address, user name). Never locks an account: the same user from another
    address, or after the back-off, may always try again."""

    def __init__(self, clock: Callable[[], float] = time.monotonic, max_tracked: int = MAX_TRACKED) -> None:
        self._clock = clock
        self._max_tracked = max_tracked
        self._pairs: OrderedDict[tuple[str, str], _Failures] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._pairs)

    def wait_s(self, key: tuple[str, str]) -> float:
        now = self._clock()
        with self._lock:
            failures = self._pairs.get(key)
            if failures is None:
                return 0.0
            if now - failures.last > FORGET_AFTER_S:
                del self._pairs[key]
                return 0.0
            return max(0.0, failures.blocked_until - now)

    def failed(self, key: tuple[str, str]) -> None:
        now = self._clock()
        with self._lock:
            failures = self._pairs.pop(key, None) or _Failures()
            failures.count += 1
            failures.last = now
            beyond = failures.count - FREE_FAILURES
            if beyond > 0:
                failures.blocked_until = now + min(FIRST_BACKOFF_S * 2.0 ** min(beyond - 1, 30), MAX_BACKOFF_S)
            self._pairs[key] = failures
            while len(self._pairs) > self._max_tracked:
                self._pairs.popitem(last=False)

    def succeeded(self, key: tuple[str, str]) -> None:
        with self._lock:
            self._pairs.pop(key, None)


class UserService:
    def __init__(self, sessions: sessionmaker[Session], throttle: SignInThrottle | None = None) -> None:
        self.sessions = sessions
        self.throttle = throttle or SignInThrottle()
        # bumped by every removal, role or password change made through this process: open sessions re-check
        self.generation = 0

    def add(self, username: str, password: str, role: str, by: str = "cli") -> dict[str, Any]:
        request = {"username": username, "role": role}
        if role not in ROLES:
            audit.record(self.sessions, by, "add_user", request, "invalid", "unknown role")
            raise Invalid("role", f"must be one of {ROLES}")
        with self.sessions.begin() as session:
            if session.scalar(select(m.User).where(m.User.username == username)) is not None:
                out = None
            else:
                user = m.User(username=username, password_hash=hash_password(password), role=role)
                session.add(user)
                session.flush()
                out = self._out(user)
                session.add(m.AuditEntry(actor=by, action="add_user", request=request, outcome="applied"))
        if out is None:
            audit.record(self.sessions, by, "add_user", request, "refused", "exists")
            raise Conflict(f"user {username!r} exists")
        return out

    def all(self) -> list[dict[str, Any]]:
        with self.sessions() as session:
            return [self._out(u) for u in session.scalars(select(m.User).order_by(m.User.id))]

    def delete(self, username: str, by: Principal) -> None:
        request = {"username": username}
        if username == by.username:
            audit.record(self.sessions, by.username, "delete_user", request, "refused", "own account")
            raise Conflict("an admin cannot delete their own account")
        with self.sessions.begin() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is not None:
                session.delete(user)
                session.add(m.AuditEntry(actor=by.username, action="delete_user", request=request, outcome="applied"))
        if user is None:
            audit.record(self.sessions, by.username, "delete_user", request, "refused", "no such user")
            raise NotFound(f"user {username!r}")
        self.generation += 1

    def update(self, username: str, by: str, role: str | None = None, password: str | None = None) -> dict[str, Any]:
        """Change a user's role or password (an admin's own role is theirs to keep: no admin demotes themself)."""
        request: dict[str, Any] = {"username": username, "role": role, "password": "***" if password else None}
        if role is not None and role not in ROLES:
            audit.record(self.sessions, by, "update_user", request, "invalid", "unknown role")
            raise Invalid("role", f"must be one of {ROLES}")
        if role is not None and role != "admin" and username == by:
            audit.record(self.sessions, by, "update_user", request, "refused", "own role")
            raise Conflict("an admin cannot demote their own account")
        new_hash = hash_password(password) if password else None
        with self.sessions.begin() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is not None:
                if role is not None:
                    user.role = role
                if new_hash is not None:
                    user.password_hash = new_hash
                session.flush()
                out = self._out(user)
                session.add(m.AuditEntry(actor=by, action="update_user", request=request, outcome="applied"))
        if user is None:
            audit.record(self.sessions, by, "update_user", request, "refused", "no such user")
            raise NotFound(f"user {username!r}")
        self.generation += 1
        return out

    def authenticate(self, username: str, password: str, client: str = "unknown") -> Principal | None:
        """The user, or None for a wrong name or password (which cost the same); SignInThrottled while the
        (client address, user name) pair is backing off."""
        key = (client, username[:64])
        request = {"username": username[:64], "client": client}
        wait = self.throttle.wait_s(key)
        if wait > 0:
            audit.record(self.sessions, username, "sign_in", request, "throttled", f"retry in {wait:.1f} s")
            raise SignInThrottled(wait)
        rehash = False
        with self.sessions() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is None:
                spend_equal_work(password)
                principal = None
            else:
                check = check_password(password, user.password_hash)
                principal = Principal(user.username, user.role) if check.ok else None
                rehash = check.ok and check.rehash
        if principal is None:
            self.throttle.failed(key)
            audit.record(self.sessions, username, "sign_in", request, "refused", "wrong user name or password")
            return None
        self.throttle.succeeded(key)
        if rehash:
            self._store_hash(principal.username, hash_password(password))
        return principal

    def _store_hash(self, username: str, password_hash: str) -> None:
        with self.sessions.begin() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is not None:
                user.password_hash = password_hash

    def lookup(self, username: str) -> Principal | None:
        with self.sessions() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            return Principal(user.username, user.role) if user is not None else None

    def ensure_admin(self, password: str | None) -> str | None:
        """On first start: create `admin`. Returns the generated password when none was given."""
        if self.count() > 0:
            return None
        generated = None
        if not password:
            password = generated = secrets.token_urlsafe(12)
        self.add("admin", password, "admin", by="first start")
        return generated

    def count(self) -> int:
        with self.sessions() as session:
            return session.scalar(select(func.count()).select_from(m.User)) or 0

    def secret(self, configured: str | None, key_file: Path | None = None) -> str:
        """The token-signing key: PAMLAB_SECRET_KEY, else the key file, else one kept in the database."""
        if configured:
            return _checked_secret(configured, "PAMLAB_SECRET_KEY")
        if key_file is not None:
            if not key_file.exists():
                write_secret_file(key_file)
            return _checked_secret(key_file.read_text().strip(), str(key_file))
        with self.sessions.begin() as session:
            row = session.get(m.Secret, "token_key")
            if row is None:
                row = m.Secret(name="token_key", value=new_secret())
                session.add(row)
            return row.value

    def rotate_secret(self) -> None:
        """A new signing key in the database: every token signed before is refused once the service restarts."""
        with self.sessions.begin() as session:
            row = session.get(m.Secret, "token_key")
            if row is None:
                session.add(m.Secret(name="token_key", value=new_secret()))
            else:
                row.value = new_secret()
            session.add(m.AuditEntry(actor="cli", action="rotate_secret", request={}, outcome="applied"))

    @staticmethod
    def _out(user: m.User) -> dict[str, Any]:
        return {"id": user.id, "username": user.username, "role": user.role, "created_at": user.created_at}


def new_secret() -> str:
    return secrets.token_urlsafe(48)


def write_secret_file(path: Path) -> None:
    """A new key, readable by its owner only, replacing the file in one step."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".new")
    fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(new_secret() + "\n")
    os.replace(partial, path)


def _checked_secret(value: str, source: str) -> str:
    if len(value) < MIN_SECRET_CHARS:
        raise ValueError(f"{source}: the signing key needs at least {MIN_SECRET_CHARS} characters")
    return value


class PresetService:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def save(self, user: Principal, name: str, controller: str, gains: GainChanges) -> dict[str, Any]:
        from app.services.control import check_gains

        request = {"name": name, "controller": controller, "gains": gains}
        try:
            check_gains(controller, gains)
        except Invalid as exc:
            audit.record(self.sessions, user.username, "save_preset", request, "invalid", str(exc))
            raise
        stored = dict(gains)
        with self.sessions.begin() as session:
            preset = session.scalar(select(m.Preset).where(m.Preset.name == name))
            if preset is None:
                preset = m.Preset(name=name, controller=controller, gains=stored, created_by=user.username)
                session.add(preset)
            else:
                preset.controller, preset.gains, preset.created_by = controller, stored, user.username
            session.flush()
            entry = m.AuditEntry(actor=user.username, action="save_preset", request=request, outcome="applied")
            entry.detail = f"id {preset.id}"
            session.add(entry)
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

    def delete(self, user: Principal, preset_id: int) -> None:
        request = {"id": preset_id}
        with self.sessions.begin() as session:
            preset = session.get(m.Preset, preset_id)
            if preset is not None:
                session.delete(preset)
                session.add(
                    m.AuditEntry(actor=user.username, action="delete_preset", request=request, outcome="applied")
                )
        if preset is None:
            audit.record(self.sessions, user.username, "delete_preset", request, "refused", "no such preset")
            raise NotFound(f"preset {preset_id}")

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
