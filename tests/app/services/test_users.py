"""Users and sign-in (app/services/users.py): a token names its user by id and token version, which a
removal, a password or role change and "sign out everywhere" end; the last admin stays; the throttle counts
per address before any hash; throttled tries share an audit row; sign-ins are audited."""

from __future__ import annotations

import threading
import time
from types import SimpleNamespace

import pytest
from fastapi import HTTPException
from sqlalchemy import select

from app.api.deps import principal_from_token
from app.auth import HASHING, Principal, Tokens
from app.db import models as m
from app.db.engine import make_engine, migrate, session_factory
from app.services.errors import Conflict
from app.services.sign_in_throttle import ADDRESS_FREE_FAILURES, FREE_FAILURES, SignInThrottle, SignInThrottled
from app.services.users import UserService

KEY = "k" * 48


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def users(database_url: str) -> UserService:  # SQLite, and PostgreSQL where there is one (tests/app/conftest.py)
    migrate(database_url)
    service = UserService(session_factory(make_engine(database_url)))
    service.add("admin", "admin-password", "admin")
    return service


def frozen_clock(users: UserService) -> None:
    """The throttle on a clock that stands still: no back-off runs out while a test's tries go on."""
    clock = FakeClock()
    users.throttle = SignInThrottle(clock)
    users.address_throttle = SignInThrottle(clock, free=ADDRESS_FREE_FAILURES, at_once=1)


def services(users: UserService) -> SimpleNamespace:
    return SimpleNamespace(tokens=Tokens(KEY, 60), users=users)


def signed_in(users: UserService, name: str, password: str) -> str:
    principal = users.authenticate(name, password, "10.0.0.2")
    assert principal is not None
    return services(users).tokens.issue(principal)


def refused(users: UserService, token: str) -> str:
    with pytest.raises(HTTPException) as caught:
        principal_from_token(services(users), token)  # type: ignore[arg-type]
    assert caught.value.status_code == 401
    return str(caught.value.detail)


def admin(users: UserService) -> Principal:
    found = users.lookup("admin")
    assert found is not None
    return found


def test_a_removed_users_token_does_not_pass_for_a_new_user_of_the_same_name(users: UserService):
    users.add("ghost", "ghost-password", "viewer")
    token = signed_in(users, "ghost", "ghost-password")
    assert principal_from_token(services(users), token).role == "viewer"  # type: ignore[arg-type]
    users.delete("ghost", by=admin(users))
    users.add("ghost", "other-password", "admin")  # the last row removed: SQLite would hand out its id again
    assert refused(users, token) == "user removed"
    old_id = services(users).tokens.verify(token).user_id
    assert users.lookup("ghost").user_id == old_id + 1  # type: ignore[union-attr]  # ids are never reused


def test_a_password_change_a_role_change_and_signing_out_everywhere_end_the_users_tokens(users: UserService):
    users.add("olga", "olga-password", "operator")
    before = signed_in(users, "olga", "olga-password")
    users.update("olga", by="admin", password="new-password")
    assert "sign in again" in refused(users, before)

    before = signed_in(users, "olga", "new-password")
    users.update("olga", by="admin", role="viewer")
    assert refused(users, before) == "role changed to viewer; sign in again"

    first, second = signed_in(users, "olga", "new-password"), signed_in(users, "olga", "new-password")
    caller = principal_from_token(services(users), first)  # type: ignore[arg-type]
    users.sign_out_everywhere(caller)
    assert "signed out" in refused(users, first) and "signed out" in refused(users, second)
    after = signed_in(users, "olga", "new-password")
    assert principal_from_token(services(users), after).username == "olga"  # type: ignore[arg-type]
    kept = signed_in(users, "admin", "admin-password")
    users.update("olga", by="admin", role="viewer")  # the role it has: nothing changes, nothing ends
    assert principal_from_token(services(users), after).role == "viewer"  # type: ignore[arg-type]
    assert principal_from_token(services(users), kept).username == "admin"  # type: ignore[arg-type]
    with users.sessions() as session:
        rows = session.scalars(select(m.AuditEntry).where(m.AuditEntry.action == "logout_all")).all()
    assert [(r.actor, r.outcome) for r in rows] == [("olga", "applied")]


def test_the_last_admin_is_neither_removed_nor_demoted(users: UserService):
    someone = Principal("someone", "admin")  # whoever asks (the API refuses an admin's own account before this)
    with pytest.raises(Conflict, match="last admin"):
        users.delete("admin", by=someone)
    with pytest.raises(Conflict, match="last admin"):
        users.update("admin", by="someone", role="operator")
    assert users.lookup("admin").role == "admin"  # type: ignore[union-attr]
    users.add("second", "second-password", "admin")
    users.update("admin", by="second", role="operator")  # another admin is left: allowed
    with pytest.raises(Conflict, match="last admin"):
        users.delete("second", by=someone)
    users.update("admin", by="second", role="admin")
    users.delete("second", by=admin(users))
    with users.sessions() as session:
        last = select(m.AuditEntry).where(m.AuditEntry.outcome == "refused", m.AuditEntry.detail == "the last admin")
        refusals = session.scalars(last).all()
    assert len(refusals) == 3


def test_two_admins_removing_each_other_at_once_leave_one(database_url: str):
    migrate(database_url)
    users = UserService(session_factory(make_engine(database_url)))
    for round_ in range(5):
        users.add(f"a{round_}", "a-long-password", "admin")
        users.add(f"b{round_}", "a-long-password", "admin")
        a, b = users.lookup(f"a{round_}"), users.lookup(f"b{round_}")
        outcomes: list[str] = []
        go = threading.Barrier(2)

        def remove(name: str, by: Principal, go: threading.Barrier, outcomes: list[str]) -> None:
            go.wait()
            try:
                users.delete(name, by=by)
                outcomes.append("removed")
            except Conflict:
                outcomes.append("refused")

        threads = [
            threading.Thread(target=remove, args=(f"b{round_}", a, go, outcomes)),
            threading.Thread(target=remove, args=(f"a{round_}", b, go, outcomes)),
        ]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(30.0)
        assert sorted(outcomes) == ["refused", "removed"]
        with users.sessions() as session:
            admins = session.scalars(select(m.User.username).where(m.User.role == "admin")).all()
        assert len(admins) == 1
        with users.sessions.begin() as session:
            for row in session.scalars(select(m.User)):
                session.delete(row)


def test_the_sixth_try_of_a_pair_waits(users: UserService):
    for _ in range(FREE_FAILURES):
        assert users.authenticate("admin", "wrong-password", "10.0.0.9") is None
    with pytest.raises(SignInThrottled):
        users.authenticate("admin", "admin-password", "10.0.0.9")  # even the right password: not checked


def test_an_address_spraying_user_names_is_slowed_by_its_address(users: UserService):
    frozen_clock(users)
    for i in range(ADDRESS_FREE_FAILURES):
        assert users.authenticate(f"name-{i}", "wrong-password", "10.0.0.66") is None
    for i in range(50):
        with pytest.raises(SignInThrottled, match="from this address;"):
            users.authenticate(f"fresh-name-{i}", "wrong-password", "10.0.0.66")
    assert users.authenticate("admin", "admin-password", "10.0.0.2") is not None  # elsewhere: at once
    with users.sessions() as session:
        throttled = session.scalars(select(m.AuditEntry).where(m.AuditEntry.outcome == "throttled")).all()
    assert len(throttled) == 1  # the address's row, whatever the names
    assert throttled[0].actor == "-" and throttled[0].request["count"] == 50
    assert throttled[0].request["username"] == "fresh-name-49" and "backing off" in (throttled[0].detail or "")


def test_tries_sent_together_past_the_free_ones_are_checked_one_at_a_time():
    clock = FakeClock()
    throttle = SignInThrottle(clock, free=3)
    key = ("10.0.0.5", "olga")
    assert throttle.begin(key) == (0.0, False) and throttle.begin(key) == (0.0, False)  # free: side by side
    throttle.failed(key)
    throttle.failed(key)
    assert throttle.begin(key) == (0.0, False)  # the last free try, still being checked ...
    assert throttle.begin(key) == (1.0, True)  # ... so the one beside it waits instead of reaching the hash
    throttle.failed(key)
    assert throttle.begin(key) == (1.0, False)  # backing off
    clock.now += throttle.wait_s(key)
    assert throttle.begin(key) == (0.0, False)
    assert throttle.begin(key)[1] and throttle.begin(key)[1]
    throttle.release(key)  # ended unchecked: not a failure, and the next may go
    assert throttle.begin(key) == (0.0, False)


def test_an_address_is_checked_one_try_at_a_time(users: UserService):
    address = ("10.0.0.5",)
    assert users.address_throttle.begin(address) == (0.0, False)
    assert users.address_throttle.begin(address) == (1.0, True)  # not even a free one beside it
    with pytest.raises(SignInThrottled, match="another sign-in from this address is being checked"):
        users.authenticate("admin", "admin-password", "10.0.0.5")
    users.address_throttle.release(address)
    assert users.authenticate("admin", "admin-password", "10.0.0.5") is not None


def test_throttled_tries_share_one_audit_row_with_their_count_and_sign_ins_are_audited(users: UserService):
    frozen_clock(users)
    for _ in range(FREE_FAILURES):
        users.authenticate("admin", "wrong-password", "10.0.0.7")
    for _ in range(300):
        with pytest.raises(SignInThrottled):
            users.authenticate("admin", "wrong-password", "10.0.0.7")
    assert users.authenticate("admin", "admin-password", "10.0.0.8") is not None
    with users.sessions() as session:
        rows = session.scalars(select(m.AuditEntry).where(m.AuditEntry.action == "sign_in")).all()
    throttled = [r for r in rows if r.outcome == "throttled"]
    assert len(throttled) == 1
    assert throttled[0].request == {"username": "admin", "client": "10.0.0.7", "count": 300}
    assert throttled[0].detail.startswith("300 tries, the last at ")
    assert [r.request["client"] for r in rows if r.outcome == "refused"] == ["10.0.0.7"] * FREE_FAILURES
    assert [(r.actor, r.request["client"]) for r in rows if r.outcome == "applied"] == [("admin", "10.0.0.8")]


def test_a_full_hash_queue_refuses_a_sign_in_at_once_and_counts_no_failure(users: UserService):
    from app.auth import HashingBusy

    lined_up: list[object] = []
    with HASHING.turn(bounded=False):
        threads = [
            threading.Thread(target=lambda i=i: lined_up.append(users.authenticate(f"n{i}", "pw", f"10.1.0.{i}")))
            for i in range(HASHING.capacity)
        ]
        for thread in threads:
            thread.start()
        deadline = time.monotonic() + 10.0
        while HASHING.queued < HASHING.capacity:
            assert time.monotonic() < deadline
            time.sleep(0.005)
        started = time.perf_counter()
        with pytest.raises(HashingBusy):
            users.authenticate("admin", "admin-password", "10.0.0.2")
        refused_in = time.perf_counter() - started
    for thread in threads:
        thread.join(10.0)
    assert refused_in < 0.5 and lined_up == [None] * HASHING.capacity
    assert users.throttle.wait_s(("10.0.0.2", "admin")) == 0.0
    assert users.authenticate("admin", "admin-password", "10.0.0.2") is not None
