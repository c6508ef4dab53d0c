"""Users, sign-in, the first admin, and where the token-signing secret is kept."""

from __future__ import annotations

import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Hashable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.auth import ROLES, HashingBusy, Principal, check_password, hash_password, spend_equal_work
from app.db import models as m
from app.services import audit
from app.services.errors import Conflict, Invalid, NotFound
from app.services.sign_in_throttle import ADDRESS_FREE_FAILURES, MAX_TRACKED, SignInThrottle, SignInThrottled
from app.services.signing_secret import checked_secret, new_secret, write_secret_file

MERGE_THROTTLED_S = 3600.0  # throttled tries of one (address, name) share one audit row for this long


@dataclass
class _MergedRow:
    row_id: int
    count: int
    since: float


class UserService:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        throttle: SignInThrottle | None = None,
        address_throttle: SignInThrottle | None = None,
    ) -> None:
        self.sessions = sessions
        self.throttle = throttle or SignInThrottle()
        # one try at a time per address: one address cannot fill the queue in front of the hash
        self.address_throttle = address_throttle or SignInThrottle(free=ADDRESS_FREE_FAILURES, at_once=1)
        # bumped by every removal, role or password change made through this process: open sessions re-check
        self.generation = 0
        self._merged: OrderedDict[Hashable, _MergedRow] = OrderedDict()
        self._merging = threading.Lock()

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
        last_admin = False
        with self.sessions.begin() as session:
            admins = _lock_admins(session)
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is not None and user.role == "admin" and admins <= 1:
                last_admin = True
            elif user is not None:
                session.delete(user)
                session.add(m.AuditEntry(actor=by.username, action="delete_user", request=request, outcome="applied"))
        if last_admin:
            audit.record(self.sessions, by.username, "delete_user", request, "refused", "the last admin")
            raise Conflict(f"{username} is the last admin: make another user admin first")
        if user is None:
            audit.record(self.sessions, by.username, "delete_user", request, "refused", "no such user")
            raise NotFound(f"user {username!r}")
        self.generation += 1

    def update(self, username: str, by: str, role: str | None = None, password: str | None = None) -> dict[str, Any]:
        """Change a user's role or password (an admin's own role is theirs to keep: no admin demotes themself,
        and the last admin stays one). Either ends the user's sessions: their token version goes up."""
        request: dict[str, Any] = {"username": username, "role": role, "password": "***" if password else None}
        if role is not None and role not in ROLES:
            audit.record(self.sessions, by, "update_user", request, "invalid", "unknown role")
            raise Invalid("role", f"must be one of {ROLES}")
        if role is not None and role != "admin" and username == by:
            audit.record(self.sessions, by, "update_user", request, "refused", "own role")
            raise Conflict("an admin cannot demote their own account")
        new_hash = hash_password(password) if password else None
        last_admin = False
        with self.sessions.begin() as session:
            admins = _lock_admins(session)
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is not None and role is not None and role != "admin" and user.role == "admin" and admins <= 1:
                last_admin = True
            elif user is not None:
                if (role is not None and role != user.role) or new_hash is not None:
                    user.token_version += 1
                if role is not None:
                    user.role = role
                if new_hash is not None:
                    user.password_hash = new_hash
                session.flush()
                out = self._out(user)
                session.add(m.AuditEntry(actor=by, action="update_user", request=request, outcome="applied"))
        if last_admin:
            audit.record(self.sessions, by, "update_user", request, "refused", "the last admin")
            raise Conflict(f"{username} is the last admin: make another user admin first")
        if user is None:
            audit.record(self.sessions, by, "update_user", request, "refused", "no such user")
            raise NotFound(f"user {username!r}")
        self.generation += 1
        return out

    def sign_out_everywhere(self, user: Principal) -> None:
        """End every session of the user, the caller's own included: their token version goes up."""
        request = {"username": user.username}
        with self.sessions.begin() as session:
            row = session.get(m.User, user.user_id)
            if row is not None:
                row.token_version += 1
                session.add(m.AuditEntry(actor=user.username, action="logout_all", request=request, outcome="applied"))
        if row is None:
            audit.record(self.sessions, user.username, "logout_all", request, "refused", "no such user")
            raise NotFound(f"user {user.username!r}")
        self.generation += 1

    def authenticate(self, username: str, password: str, client: str = "unknown") -> Principal | None:
        """The user, or None for a wrong name or password (which cost the same); SignInThrottled while the
        client address, or the (client address, user name) pair, is backing off; HashingBusy when the queue
        in front of the password hash is full."""
        address, key = (client,), (client, username[:64])
        request = {"username": username[:64], "client": client}
        # the address first: a flood that sprays user names is slowed by its address alone
        wait, busy = self.address_throttle.begin(address)
        if wait > 0:
            why = "another try from this address was being checked" if busy else "this address is backing off"
            # one row for the address, whatever the names it sprays
            self._throttled(address, audit.ANONYMOUS, request, "throttled", f"{why}: retry in {wait:.1f} s")
            raise SignInThrottled(wait, per_user=False, busy=busy)
        wait, busy = self.throttle.begin(key)
        if wait > 0:
            self.address_throttle.release(address)
            self._throttled(key, request["username"], request, "throttled", f"retry in {wait:.1f} s")
            raise SignInThrottled(wait, busy=busy)
        rehash = False
        try:
            with self.sessions() as session:
                user = session.scalar(select(m.User).where(m.User.username == username))
                if user is None:
                    spend_equal_work(password, bounded=True)
                    principal = None
                else:
                    check = check_password(password, user.password_hash, bounded=True)
                    principal = self._principal(user) if check.ok else None
                    rehash = check.ok and check.rehash
        except BaseException as exc:
            self.throttle.release(key)
            self.address_throttle.release(address)
            if isinstance(exc, HashingBusy):
                self._throttled(address, audit.ANONYMOUS, request, "refused", "the sign-in queue was full (HTTP 503)")
            raise
        with self._merging:  # the next throttled try of this pair, or address, starts a row of its own
            self._merged.pop(key, None)
            self._merged.pop(address, None)
        if principal is None:
            self.throttle.failed(key)
            self.address_throttle.failed(address)
            audit.record(self.sessions, username, "sign_in", request, "refused", "wrong user name or password")
            return None
        self.throttle.succeeded(key)
        self.address_throttle.release(address)  # an address's failures stay: one good account clears nothing
        audit.record(self.sessions, principal.username, "sign_in", request, "applied")
        if rehash:
            self._store_hash(principal.username, hash_password(password))
        return principal

    def _throttled(self, key: Hashable, actor: str, request: dict[str, Any], outcome: str, detail: str) -> None:
        """One audit row for the repeated throttled tries of a pair (or an address), counted, with the last
        one's name and time; a new row after an hour, or after a try of the pair (or address) was checked."""
        now, at = time.monotonic(), datetime.now(UTC)
        with self._merging, self.sessions.begin() as session:
            merged = self._merged.get(key)
            row = session.get(m.AuditEntry, merged.row_id) if merged is not None else None
            fresh = merged is not None and now - merged.since < MERGE_THROTTLED_S
            if merged is not None and row is not None and row.outcome == outcome and fresh:
                merged.count += 1
                row.request = {**request, "count": merged.count}
                row.detail = f"{merged.count} tries, the last at {at.isoformat(timespec='seconds')}: {detail}"
                return
            row = m.AuditEntry(actor=actor, action="sign_in", request={**request, "count": 1}, outcome=outcome)
            row.detail = detail
            session.add(row)
            session.flush()
            self._merged[key] = _MergedRow(row.id, 1, now)
            self._merged.move_to_end(key)
            while len(self._merged) > MAX_TRACKED:
                self._merged.popitem(last=False)

    def _store_hash(self, username: str, password_hash: str) -> None:
        with self.sessions.begin() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            if user is not None:
                user.password_hash = password_hash

    def lookup(self, username: str) -> Principal | None:
        with self.sessions() as session:
            user = session.scalar(select(m.User).where(m.User.username == username))
            return self._principal(user) if user is not None else None

    def by_id(self, user_id: int) -> Principal | None:
        """The user of that id as the database has it now (its role and token version)."""
        with self.sessions() as session:
            user = session.get(m.User, user_id)
            return self._principal(user) if user is not None else None

    @staticmethod
    def _principal(user: m.User) -> Principal:
        return Principal(user.username, user.role, user_id=user.id, token_version=user.token_version)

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
            return checked_secret(configured, "PAMLAB_SECRET_KEY")
        if key_file is not None:
            if not key_file.exists():
                write_secret_file(key_file)
            return checked_secret(key_file.read_text().strip(), str(key_file))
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


def _lock_admins(session: Session) -> int:
    """The number of admins, their rows locked until the transaction ends: two admins removing or demoting
    each other at once cannot both see the other as the one left (a write first, so that SQLite takes its
    write lock before the count, and PostgreSQL waits on rows another transaction is changing)."""
    touch = update(m.User).where(m.User.role == "admin").values(role=m.User.role)
    result = session.execute(touch.execution_options(synchronize_session=False))
    return int(result.rowcount)  # type: ignore[attr-defined]
