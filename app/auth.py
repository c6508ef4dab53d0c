"""Passwords (Argon2id; scrypt hashes of older versions verified and replaced), bearer tokens (JWT, HS256)
and roles."""

from __future__ import annotations

import base64
import hashlib
import hmac
import math
import secrets
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import jwt
from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError

ROLES = ("viewer", "operator", "admin")
_RANK = {role: i for i, role in enumerate(ROLES)}
# OWASP's first Argon2id option (19 MiB, t=2, p=1): one thread, so that a sign-in keeps one core at most
# and the web process's heartbeat thread its share of the other (RFC 9106's p=4 took four threads and up to
# a second on a loaded 2-core rig PC)
_HASHER = PasswordHasher(time_cost=2, memory_cost=19 * 1024, parallelism=1)
# sign-ins that may wait for the hash at once, the one hashing included: more are answered at once
# (HashingBusy, 503), so that a flood of sign-ins delays a legitimate one by three hashes at most
HASH_QUEUE = 3


class HashingBusy(RuntimeError):
    """As many sign-ins as HASH_QUEUE are waiting for the hash already."""


class HashQueue:
    """One hash at a time (a burst queues here instead of taking every core), with a bounded queue for
    sign-ins in front of it; the hashes of signed-in admins (new users, new passwords) always wait."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.queued = 0  # sign-ins waiting for the hash or being hashed
        self._hashing = threading.Lock()
        self._count = threading.Lock()

    @contextmanager
    def turn(self, bounded: bool) -> Iterator[None]:
        if bounded:
            with self._count:
                if self.queued >= self.capacity:
                    raise HashingBusy(f"{self.capacity} sign-ins are being checked already; retry in a second")
                self.queued += 1
        try:
            with self._hashing:
                yield
        finally:
            if bounded:
                with self._count:
                    self.queued -= 1


HASHING = HashQueue(HASH_QUEUE)


def hash_password(password: str) -> str:
    with HASHING.turn(bounded=False):
        return _HASHER.hash(password)


@dataclass(frozen=True)
class PasswordCheck:
    ok: bool
    rehash: bool  # the stored hash is of an older scheme or weaker parameters: store a new one


def check_password(password: str, stored: str, bounded: bool = False) -> PasswordCheck:
    """With `bounded` (a sign-in), HashingBusy at once when the queue in front of the hash is full."""
    with HASHING.turn(bounded):
        if stored.startswith("scrypt$"):
            return PasswordCheck(_verify_scrypt(password, stored), rehash=True)
        try:
            _HASHER.verify(stored, password)
        except (VerifyMismatchError, VerificationError, InvalidHashError):
            return PasswordCheck(False, rehash=False)
        return PasswordCheck(True, rehash=_HASHER.check_needs_rehash(stored))


def verify_password(password: str, stored: str) -> bool:
    return check_password(password, stored).ok


# checked against when the user name is unknown, so that an unknown name costs what a wrong password does
_UNKNOWN_USER_HASH = _HASHER.hash(secrets.token_urlsafe(16))


def spend_equal_work(password: str, bounded: bool = False) -> None:
    check_password(password, _UNKNOWN_USER_HASH, bounded)


def _verify_scrypt(password: str, stored: str) -> bool:
    try:
        _scheme, n, r, p, salt, digest = stored.split("$")
        candidate = hashlib.scrypt(
            password.encode(), salt=base64.b64decode(salt), n=int(n), r=int(r), p=int(p), dklen=32
        )
        return hmac.compare_digest(candidate, base64.b64decode(digest))
    except ValueError:
        return False


def scrypt_hash(password: str) -> str:
    """The scheme of versions before 0.2, kept to test the upgrade path."""
    n, r, p = 2**14, 8, 1
    salt = secrets.token_bytes(16)
    digest = hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, dklen=32)
    return f"scrypt${n}${r}${p}${base64.b64encode(salt).decode()}${base64.b64encode(digest).decode()}"


def role_at_least(role: str, needed: str) -> bool:
    return _RANK.get(role, -1) >= _RANK[needed]


@dataclass(frozen=True)
class Principal:
    username: str
    role: str
    expires_at: float = math.inf  # UNIX time the token it came from expires
    user_id: int = 0  # the users row: a user removed and added again under the same name is another one
    token_version: int = 0  # the user's token version when the token was signed (users.token_version)


class TokenError(ValueError):
    pass


# a token from this service is never issued in the future; this much clock step is forgiven
CLOCK_STEP_S = 5.0


class Tokens:
    def __init__(self, key: str, minutes: int) -> None:
        self._key = key
        self._minutes = minutes

    def issue(self, user: Principal, scope: str | None = None) -> str:
        """A bearer token for the API; with a scope, a token good for that one use only (and never the API),
        expiring with the token `user` came from."""
        now = datetime.now(UTC).replace(microsecond=0)  # iat and exp are whole seconds: exp - iat is exact
        expires = now + timedelta(minutes=self._minutes)
        if scope is not None and math.isfinite(user.expires_at):
            expires = min(expires, datetime.fromtimestamp(user.expires_at, UTC))
        claims: dict[str, object] = {
            "sub": user.username,
            "uid": user.user_id,
            "ver": user.token_version,
            "role": user.role,
            "iat": now,
            "exp": expires,
            "jti": secrets.token_urlsafe(12),
        }
        if scope is not None:
            claims["scope"] = scope
        return jwt.encode(claims, self._key, algorithm="HS256")

    def verify(self, token: str, scope: str | None = None) -> Principal:
        """The user, role and token version the token claims; its signature, issue time, expiry, lifetime
        and scope checked, nothing else read (the database's view of the user is the caller's to check)."""
        try:
            claims = jwt.decode(
                token,
                self._key,
                algorithms=["HS256"],
                options={"require": ["exp", "iat", "sub", "uid", "ver"]},
                leeway=CLOCK_STEP_S,
            )
        except jwt.PyJWTError as exc:
            raise TokenError(str(exc)) from None
        role = claims.get("role")
        if (
            role not in ROLES
            or not isinstance(claims["sub"], str)
            or not _is_int(claims["uid"])
            or not _is_int(claims["ver"])
            or not _is_number(claims["exp"])
            or not _is_number(claims["iat"])
        ):
            raise TokenError("malformed token")
        # a validly signed token that outlives what this service issues (a leaked key's, or an older
        # configuration's) is refused: no token lasts longer than PAMLAB_TOKEN_MINUTES
        if claims["exp"] - claims["iat"] > self._minutes * 60:
            raise TokenError(f"a token for longer than {self._minutes} min")
        if claims.get("scope") != scope:
            raise TokenError(f"a token for {claims.get('scope') or 'the API'}, not for {scope or 'the API'}")
        return Principal(claims["sub"], role, float(claims["exp"]), claims["uid"], claims["ver"])


def _is_int(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


TICKET_LIFETIME_S = 30.0
MAX_OUTSTANDING_TICKETS = 10_000


class Tickets:
    """Single-use tickets for a WebSocket's sign-in: short-lived, so that one in a URL (and an access log)
    is worthless by the time anyone reads it, and never the bearer token itself."""

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self._issued: OrderedDict[str, tuple[float, Principal]] = OrderedDict()
        self._lock = threading.Lock()

    def issue(self, user: Principal) -> tuple[str, float]:
        ticket = secrets.token_urlsafe(24)
        now = self._clock()
        with self._lock:
            while self._issued and (
                len(self._issued) >= MAX_OUTSTANDING_TICKETS or next(iter(self._issued.values()))[0] < now
            ):
                self._issued.popitem(last=False)
            self._issued[ticket] = (now + TICKET_LIFETIME_S, user)
        return ticket, TICKET_LIFETIME_S

    def take(self, ticket: str) -> Principal | None:
        with self._lock:
            entry = self._issued.pop(ticket, None)
        if entry is None or entry[0] < self._clock():
            return None
        return entry[1]
