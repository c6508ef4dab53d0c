"""Sign-in, sessions and exposure: throttling without lock-out, equal work for unknown users, password
upgrades, WebSockets that end with their session, and the 3D view behind sign-in."""

from __future__ import annotations

import asyncio
import json
import statistics
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import jwt
import pytest
import websockets
from fastapi import FastAPI

from app.api.deps import ClaimedViewer, Viewer
from app.auth import Principal, Tokens, check_password, scrypt_hash
from app.db.engine import make_engine, migrate, session_factory
from app.services.sign_in_throttle import FREE_FAILURES, MAX_BACKOFF_S, SignInThrottle, SignInThrottled
from app.services.users import UserService
from tests.app.conftest import ADMIN_PASSWORD, Server, free_port, start_server, stop_server

SECRET_KEY = "k" * 48  # so that a test can sign a token of its own (a short-lived one)


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def test_back_off_grows_per_address_and_user_and_never_locks_the_account():
    clock = FakeClock()
    throttle = SignInThrottle(clock, max_tracked=100)
    attacker, operator = ("10.0.0.66", "admin"), ("10.0.0.2", "admin")
    waits = []
    for _ in range(FREE_FAILURES + 12):
        waits.append(throttle.wait_s(attacker))
        throttle.failed(attacker)
    # five free tries (README), then a wait: the sixth is not checked
    assert waits[:FREE_FAILURES] == [0.0] * FREE_FAILURES and waits[FREE_FAILURES] > 0
    backoffs = [throttle.wait_s(attacker)]
    for _ in range(3):
        clock.now += backoffs[-1]
        throttle.failed(attacker)
        backoffs.append(throttle.wait_s(attacker))
    assert backoffs[-1] == MAX_BACKOFF_S  # capped, and a wait, never a lock
    assert throttle.wait_s(operator) == 0.0  # the same user from elsewhere
    throttle.failed(operator)
    throttle.succeeded(operator)
    assert throttle.wait_s(operator) == 0.0
    for i in range(500):
        throttle.failed((f"10.1.{i // 250}.{i % 250}", "spray"))
    assert len(throttle) == 100  # bounded: the least recently failed are forgotten


def test_growing_back_off_doubles():
    clock = FakeClock()
    throttle = SignInThrottle(clock)
    key = ("10.0.0.9", "olga")
    seen = []
    for _ in range(FREE_FAILURES + 4):
        clock.now += throttle.wait_s(key)
        throttle.failed(key)
        seen.append(throttle.wait_s(key))
    assert seen[: FREE_FAILURES - 1] == [0.0] * (FREE_FAILURES - 1)
    assert seen[FREE_FAILURES - 1 :] == pytest.approx([1.0, 2.0, 4.0, 8.0, 16.0])


def test_an_old_scrypt_hash_signs_in_once_and_is_replaced_by_argon2id(tmp_path: Path):
    url = f"sqlite:///{tmp_path / 'old.db'}"
    migrate(url)
    users = UserService(session_factory(make_engine(url)))
    users.add("old", "old-password", "operator")
    users._store_hash("old", scrypt_hash("old-password"))
    assert users.authenticate("old", "wrong-password") is None
    assert users.authenticate("old", "old-password") is not None
    from sqlalchemy import select

    from app.db import models as m

    with users.sessions() as session:
        stored = session.scalar(select(m.User.password_hash).where(m.User.username == "old"))
    assert stored.startswith("$argon2id$")
    assert check_password("old-password", stored).ok
    assert users.authenticate("old", "old-password") is not None


@pytest.fixture(scope="module")
def secure_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("secure")
    srv = start_server(
        f"sqlite:///{folder / 'pamlab.db'}",
        folder / "serve.log",
        viser_port=free_port(),
        env={"PAMLAB_SECRET_KEY": SECRET_KEY},
    )
    yield srv
    stop_server(srv)


def sign_in(server: Server, username: str, password: str, address: str) -> httpx.Response:
    transport = httpx.HTTPTransport(local_address=address)
    with httpx.Client(base_url=server.url, transport=transport, timeout=30) as client:
        return client.post("/api/auth/token", data={"username": username, "password": password})


def test_100_wrong_sign_ins_from_one_address_do_not_keep_admin_out_from_another(secure_server: Server):
    answers = [sign_in(secure_server, "admin", "wrong-password", "127.0.0.66") for _ in range(100)]
    codes = [a.status_code for a in answers]
    assert codes[:FREE_FAILURES] == [401] * FREE_FAILURES and codes[FREE_FAILURES] == 429  # five free tries
    assert codes.count(429) > 90
    throttled = next(a for a in answers if a.status_code == 429)
    assert int(throttled.headers["Retry-After"]) >= 1
    assert sign_in(secure_server, "admin", ADMIN_PASSWORD, "127.0.0.67").status_code == 200
    admin = secure_server.client(secure_server.token())
    log = admin.get("/api/audit", params={"limit": 200}).json()
    outcomes = {(a["action"], a["outcome"], a["request"].get("client")) for a in log if a["actor"] == "admin"}
    assert ("sign_in", "refused", "127.0.0.66") in outcomes and ("sign_in", "throttled", "127.0.0.66") in outcomes


def test_unknown_user_and_wrong_password_cost_the_same(secure_server: Server):
    # each attempt from its own address, so that no back-off cuts one short; medians of alternated tries.
    # Asserted generously here (a loaded 2-core machine); bench/bench_sign_in.py measures the figure.
    unknown, wrong = [], []
    for i in range(12):
        for name, into in ((f"nobody-{i}", unknown), ("admin", wrong)):
            started = time.perf_counter()
            answer = sign_in(secure_server, name, "not-the-password", f"127.0.{10 + i}.{1 + len(into) % 2}")
            into.append(time.perf_counter() - started)
            assert answer.status_code == 401 and answer.json()["detail"] == "wrong user name or password"
    ratio = statistics.median(unknown) / statistics.median(wrong)
    print(
        f"unknown/wrong sign-in time: {ratio:.2f} (medians {statistics.median(unknown) * 1e3:.0f} ms, "
        f"{statistics.median(wrong) * 1e3:.0f} ms)"
    )
    assert 0.5 < ratio < 2.0


async def _closed_after(url: str, first: dict, action: object) -> tuple[int | None, str]:
    """Sign in by first message, see the hello, run `action`, and wait for the server to close."""
    async with websockets.connect(url) as ws:
        await ws.send(json.dumps(first))
        while json.loads(await ws.recv())["type"] != "hello":
            pass
        await asyncio.to_thread(action)  # type: ignore[arg-type]
        try:
            async with asyncio.timeout(20):
                while True:
                    await ws.recv()
        except websockets.exceptions.ConnectionClosed as exc:
            return (exc.rcvd.code if exc.rcvd else None), (exc.rcvd.reason if exc.rcvd else "")
    return None, "not closed"


def test_a_websocket_ends_with_its_token_and_its_user(secure_server: Server):
    admin = secure_server.client(secure_server.token())
    url = secure_server.url.replace("http", "ws") + "/ws/telemetry?rate_hz=1"

    token = secure_server.add_user(admin, "leaving", "viewer")
    code, reason = asyncio.run(
        _closed_after(url, {"token": token}, lambda: admin.delete("/api/users/leaving").raise_for_status())
    )
    assert code == 1008 and "removed" in reason

    token = secure_server.add_user(admin, "demoted", "operator")
    demote = lambda: admin.patch("/api/users/demoted", json={"role": "viewer"}).raise_for_status()  # noqa: E731
    code, reason = asyncio.run(_closed_after(url, {"token": token}, demote))
    assert code == 1008 and "role" in reason

    soon = time.time() + 2.0
    claims = jwt.decode(admin.headers["Authorization"].split()[1], SECRET_KEY, algorithms=["HS256"])
    short = jwt.encode({**claims, "iat": int(time.time()), "exp": soon}, SECRET_KEY, algorithm="HS256")
    code, reason = asyncio.run(_closed_after(url, {"token": short}, lambda: None))
    assert code == 1008 and "expired" in reason and time.time() >= soon


def test_the_3d_view_is_served_only_through_the_web_process_and_only_signed_in(secure_server: Server):
    anonymous = secure_server.client()
    assert anonymous.get("/view3d/").status_code == 401
    assert anonymous.post("/api/view3d/session").status_code == 401
    viewer = secure_server.client(secure_server.add_user(secure_server.client(secure_server.token()), "vic", "viewer"))
    session = viewer.post("/api/view3d/session")
    assert session.status_code == 200 and session.json()["path"] == "/view3d/"
    cookie = session.cookies["pamlab_view3d"]
    assert anonymous.get("/api/me", headers={"Authorization": f"Bearer {cookie}"}).status_code == 401  # view only
    set_cookie = session.headers["set-cookie"].lower()
    assert "httponly" in set_cookie and "path=/view3d" in set_cookie and "samesite=strict" in set_cookie
    with httpx.Client(base_url=secure_server.url, cookies={"pamlab_view3d": cookie}) as browser:
        page = browser.get("/view3d/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    with httpx.Client(base_url=secure_server.url, cookies={"pamlab_view3d": "forged"}) as forger:
        assert forger.get("/view3d/").status_code == 401

    import viser

    async def first_message(cookie_value: str | None) -> str:
        headers = {"Cookie": f"pamlab_view3d={cookie_value}"} if cookie_value else {}
        url = secure_server.url.replace("http", "ws") + "/view3d"
        try:
            async with websockets.connect(
                url, additional_headers=headers, subprotocols=[f"viser-v{viser.__version__}"]
            ) as ws:
                message = await asyncio.wait_for(ws.recv(), 10)
                return f"message of {len(message)} bytes"
        except websockets.exceptions.InvalidStatus as exc:
            return f"refused {exc.response.status_code}"
        except websockets.exceptions.ConnectionClosed as exc:
            return f"closed {exc.rcvd.code if exc.rcvd else ''}"

    assert asyncio.run(first_message(cookie)).startswith("message of")
    assert asyncio.run(first_message(None)).startswith(("refused", "closed"))
    # viser itself listens on loopback only, and opens its WebSocket only to the web process's proxy
    viser_port = secure_server.client(secure_server.token()).get("/api/status").json()["viser_port"]
    assert listening_addresses(viser_port) == {"127.0.0.1"}

    async def straight_to_viser() -> str:
        url = f"ws://127.0.0.1:{viser_port}/"
        try:
            async with websockets.connect(url, subprotocols=[f"viser-v{viser.__version__}"]) as ws:
                return f"message of {len(await asyncio.wait_for(ws.recv(), 10))} bytes"
        except websockets.exceptions.ConnectionClosed as exc:
            return f"closed {exc.rcvd.code if exc.rcvd else ''}"

    assert asyncio.run(straight_to_viser()) == "closed 1008"


def listening_addresses(port: int) -> set[str]:
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                found.add("127.0.0.1" if address == "0100007F" else address)
    return found


def test_throttled_error_names_the_wait():
    assert "retry in 3 s" in str(SignInThrottled(2.2))


def test_a_ticket_is_single_use_and_short_lived():
    from app.auth import TICKET_LIFETIME_S, Tickets

    clock = FakeClock()
    tickets = Tickets(clock)
    vera = Principal("vera", "viewer")
    first, lifetime = tickets.issue(vera)
    assert lifetime == TICKET_LIFETIME_S
    assert tickets.take(first) == vera and tickets.take(first) is None
    late, _ = tickets.issue(vera)
    clock.now += TICKET_LIFETIME_S + 0.1
    assert tickets.take(late) is None
    assert tickets.take("never-issued") is None


def test_the_e_stop_signs_in_from_the_token_alone_without_the_database():
    class NoDatabase:
        def by_id(self, user_id: int) -> None:
            raise AssertionError("the database was read")

    class Services:
        tokens = Tokens(SECRET_KEY, 5)
        users = NoDatabase()

    app = FastAPI()
    app.state.services = Services()

    @app.post("/stop")
    async def stop(user: ClaimedViewer) -> dict[str, str]:
        return {"by": user.username}

    @app.get("/read")
    def read(user: Viewer) -> dict[str, str]:
        return {"by": user.username}

    token = Services.tokens.issue(Principal("vera", "viewer"))

    async def call(method: str, path: str, token: str | None) -> httpx.Response:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        async with httpx.AsyncClient(transport=httpx.ASGITransport(app), base_url="http://test") as client:
            return await client.request(method, path, headers=headers)

    assert asyncio.run(call("POST", "/stop", token)).json() == {"by": "vera"}
    assert asyncio.run(call("POST", "/stop", "forged")).status_code == 401
    assert asyncio.run(call("POST", "/stop", None)).status_code == 401
    with pytest.raises(AssertionError, match="database"):
        asyncio.run(call("GET", "/read", token))  # every other route reads the user


def test_a_removed_users_token_does_not_work_for_a_new_user_of_the_same_name(secure_server: Server):
    admin = secure_server.client(secure_server.token())
    old = secure_server.client(secure_server.add_user(admin, "ghost", "viewer"))
    admin.delete("/api/users/ghost").raise_for_status()
    again = {"username": "ghost", "password": "other-password", "role": "admin"}
    admin.post("/api/users", json=again).raise_for_status()
    answer = old.get("/api/users")
    assert answer.status_code == 401 and answer.json()["detail"] == "user removed"
    admin.delete("/api/users/ghost").raise_for_status()


def test_tokens_without_an_issue_time_or_longer_than_the_configured_lifetime_are_refused(secure_server: Server):
    claims = jwt.decode(secure_server.token(), SECRET_KEY, algorithms=["HS256"])
    forever = jwt.encode({**claims, "exp": 253402300799}, SECRET_KEY, algorithm="HS256")  # the year 9999
    undated = jwt.encode({k: v for k, v in claims.items() if k != "iat"}, SECRET_KEY, algorithm="HS256")
    anonymous = secure_server.client()
    for token in (forever, undated):
        assert anonymous.get("/api/me", headers={"Authorization": f"Bearer {token}"}).status_code == 401
        assert anonymous.post("/api/estop", headers={"Authorization": f"Bearer {token}"}).status_code == 401


def test_signing_out_everywhere_ends_every_session_of_the_caller_only(secure_server: Server):
    admin = secure_server.client(secure_server.token())
    first = secure_server.add_user(admin, "leaver", "operator")
    second = secure_server.token("leaver", "leaver-password")
    answer = secure_server.client(first).post("/api/auth/logout-all")
    assert answer.status_code == 204
    for token in (first, second):
        refused = secure_server.client(token).get("/api/me")
        assert refused.status_code == 401 and "signed out" in refused.json()["detail"]
    assert admin.get("/api/me").status_code == 200  # another user's session goes on
    assert secure_server.client(secure_server.token("leaver", "leaver-password")).get("/api/me").status_code == 200
    rows = admin.get("/api/audit", params={"limit": 50}).json()
    assert any(r["action"] == "logout_all" and r["actor"] == "leaver" and r["outcome"] == "applied" for r in rows)


def test_a_ticket_of_a_user_removed_since_opens_no_socket(secure_server: Server):
    admin = secure_server.client(secure_server.token())
    leaving = secure_server.client(secure_server.add_user(admin, "ticketed", "viewer"))
    ticket = leaving.post("/api/ws-ticket").json()["ticket"]
    admin.delete("/api/users/ticketed").raise_for_status()
    url = secure_server.url.replace("http", "ws") + f"/ws/telemetry?rate_hz=1&ticket={ticket}"

    async def attempt() -> str:
        try:
            async with websockets.connect(url) as ws:
                return json.loads(await asyncio.wait_for(ws.recv(), 10))["type"]
        except websockets.exceptions.InvalidStatus as exc:
            return f"refused {exc.response.status_code}"

    assert asyncio.run(attempt()) == "refused 403"


def test_a_flood_spraying_user_names_from_one_address_reaches_the_hash_a_bounded_number_of_times(
    secure_server: Server,
):
    from concurrent.futures import ThreadPoolExecutor

    from app.services.sign_in_throttle import ADDRESS_FREE_FAILURES

    def flood(flooder: int) -> list[int]:
        return [sign_in(secure_server, f"spray-{flooder}-{i}", "guess", "127.0.0.90").status_code for i in range(25)]

    with ThreadPoolExecutor(4) as pool:
        codes = [code for codes in pool.map(flood, range(4)) for code in codes]
    assert set(codes) <= {401, 429, 503} and 429 in codes
    # one try at a time from the address, at most its free tries, and one each time its back-off (1 s, 2 s,
    # 4 s, ...) ran out: not the 100 that 100 user names with five free tries each had
    assert codes.count(401) <= ADDRESS_FREE_FAILURES + 6, codes
    assert sign_in(secure_server, "admin", ADMIN_PASSWORD, "127.0.0.91").status_code == 200
