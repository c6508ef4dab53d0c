"""Bearer tokens: the claims a token must carry (user id, token version, issue time), the lifetime it may
claim, and the bounded queue in front of the password hash."""

from __future__ import annotations

import threading
import time

import jwt
import pytest

from app.auth import HASHING, HashingBusy, HashQueue, Principal, TokenError, Tokens, check_password, hash_password

KEY = "k" * 48
MINUTES = 60


def signed(claims: dict[str, object]) -> str:
    return jwt.encode(claims, KEY, algorithm="HS256")


def good_claims(**changes: object) -> dict[str, object]:
    now = int(time.time())
    claims: dict[str, object] = {"sub": "vera", "uid": 7, "ver": 3, "role": "viewer", "iat": now, "exp": now + 600}
    claims.update(changes)
    return claims


def test_a_token_carries_the_users_id_and_token_version():
    tokens = Tokens(KEY, MINUTES)
    claimed = tokens.verify(tokens.issue(Principal("vera", "viewer", user_id=7, token_version=3)))
    assert (claimed.username, claimed.role, claimed.user_id, claimed.token_version) == ("vera", "viewer", 7, 3)
    assert claimed.expires_at == pytest.approx(time.time() + MINUTES * 60, abs=2.0)
    assert tokens.verify(signed(good_claims())).user_id == 7


@pytest.mark.parametrize("missing", ["iat", "uid", "ver", "exp", "sub"])
def test_a_token_without_its_issue_time_user_id_or_version_is_refused(missing: str):
    claims = good_claims()
    del claims[missing]
    with pytest.raises(TokenError):
        Tokens(KEY, MINUTES).verify(signed(claims))


@pytest.mark.parametrize(
    "changes",
    [
        {"uid": "7"},
        {"uid": True},
        {"ver": 1.5},
        {"ver": None},
        {"iat": "yesterday"},
        {"role": "root"},
        {"sub": 7},
    ],
)
def test_malformed_claims_are_refused(changes: dict[str, object]):
    with pytest.raises(TokenError):
        Tokens(KEY, MINUTES).verify(signed(good_claims(**changes)))


def test_a_validly_signed_token_longer_than_the_configured_lifetime_is_refused():
    tokens = Tokens(KEY, MINUTES)
    now = int(time.time())
    with pytest.raises(TokenError, match="longer than 60 min"):
        tokens.verify(signed(good_claims(exp=253402300799)))  # the year 9999
    with pytest.raises(TokenError, match="longer than"):
        tokens.verify(signed(good_claims(iat=now - 10, exp=now - 10 + MINUTES * 60 + 1)))
    assert tokens.verify(signed(good_claims(iat=now - 10, exp=now - 10 + MINUTES * 60))).user_id == 7
    with pytest.raises(TokenError, match="not yet valid"):
        tokens.verify(signed(good_claims(iat=now + 600, exp=now + 900)))  # issued in the future


def test_a_scoped_token_is_for_its_scope_only_and_expires_with_its_source():
    tokens = Tokens(KEY, MINUTES)
    source = tokens.verify(tokens.issue(Principal("vera", "viewer", user_id=7, token_version=3)))
    soon = Principal("vera", "viewer", time.time() + 30.0, 7, 3)
    scoped = tokens.issue(soon, scope="view3d")
    assert tokens.verify(scoped, scope="view3d").expires_at == pytest.approx(soon.expires_at, abs=1.0)
    with pytest.raises(TokenError, match="not for the API"):
        tokens.verify(scoped)
    assert source.expires_at > soon.expires_at


def _wait_until(condition, timeout_s: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)


def test_the_queue_in_front_of_the_hash_answers_at_once_when_full():
    queue = HashQueue(2)
    entered = threading.Event()
    release = threading.Event()

    def hold() -> None:
        with queue.turn(bounded=True):
            entered.set()
            release.wait(10.0)

    def wait_in_line() -> None:
        with queue.turn(bounded=True):
            pass

    holder = threading.Thread(target=hold)
    holder.start()
    entered.wait(10.0)
    waiter = threading.Thread(target=wait_in_line)
    waiter.start()
    _wait_until(lambda: queue.queued == 2)
    started = time.perf_counter()
    with pytest.raises(HashingBusy), queue.turn(bounded=True):
        pass
    refused_in = time.perf_counter() - started
    unbounded: list[str] = []  # an admin's hash (new user, new password) waits in line instead

    def admin_hash() -> None:
        with queue.turn(bounded=False):
            unbounded.append("hashed")

    admin = threading.Thread(target=admin_hash)
    admin.start()
    release.set()
    for thread in (holder, waiter, admin):
        thread.join(10.0)
    assert unbounded == ["hashed"] and queue.queued == 0 and refused_in < 0.05


def test_the_services_hash_queue_takes_sign_ins_one_hash_at_a_time():
    stored = hash_password("a-long-password")
    with HASHING.turn(bounded=False):  # the hash is taken: sign-ins line up behind it, up to the bound
        lined_up = []
        threads = [
            threading.Thread(target=lambda: lined_up.append(check_password("a-long-password", stored, bounded=True)))
            for _ in range(HASHING.capacity)
        ]
        for thread in threads:
            thread.start()
        _wait_until(lambda: HASHING.queued == HASHING.capacity)
        with pytest.raises(HashingBusy):
            check_password("a-long-password", stored, bounded=True)
    for thread in threads:
        thread.join(10.0)
    assert [c.ok for c in lined_up] == [True] * HASHING.capacity and HASHING.queued == 0
