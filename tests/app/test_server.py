"""End to end over HTTP and WebSocket against a real `pamlab serve`."""

from __future__ import annotations

import asyncio
import json
import math
import time

import pytest
import websockets

from tests.app.conftest import Server, stop_server
from tests.support.wait import run_ended

# the paper's 5-s lift under FF + fuzzy at 23 kg peaks at 37 deg/s measured (issue 23): admission refuses it
# (docs/admission.md); a 7-s lift and return stay within the 30-deg/s limit
RUN = {
    "payload_kg": 23,
    "controller": "ff+fuzzy",
    "trajectory": {"kind": "lift-hold-return", "lift_s": 7, "return_s": 7},
}


def telemetry_url(server: Server, token: str, rate_hz: float = 50) -> str:
    """A WebSocket URL with a fresh single-use ticket: the bearer token itself never goes into a URL."""
    ticket = server.client(token).post("/api/ws-ticket").json()["ticket"]
    return server.url.replace("http", "ws") + f"/ws/telemetry?ticket={ticket}&rate_hz={rate_hz}"


async def _watch(url: str, seconds: float) -> list[dict]:
    messages = []
    async with websockets.connect(url) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=max(0.05, end - time.monotonic()))
            except TimeoutError:
                break
            message = json.loads(raw)
            message["received"] = time.time()
            messages.append(message)
    return messages


@pytest.mark.timing
def test_a_23_kg_run_end_to_end(server: Server):
    admin = server.client(server.token())
    operator = server.client(server.add_user(admin, "olga", "operator"))
    token = operator.headers["Authorization"].split()[1]

    created = operator.post("/api/runs", json=RUN)
    assert created.status_code == 201, created.text
    run_id = created.json()["id"]
    watched = asyncio.run(_watch(telemetry_url(server, token), 8.0))
    change = operator.patch("/api/controller/gains", json={"gains": {"k_m": 1.0}})
    assert change.status_code == 200, change.text
    assert change.json()["applied"]["gains"]["k_m"] == 1.0 and change.json()["seq"] >= 2

    samples = [s for m in watched if m["type"] == "telemetry" for s in m["samples"]]
    assert len(samples) > 8.0 * 50 * 0.8  # about 50 Hz
    angles = [s["angle_deg"] for s in samples if s["run_id"] == run_id]
    assert max(angles) - min(angles) > 20.0, operator.get(f"/api/runs/{run_id}").text  # the lift began
    latency = sorted(m["received"] - m["samples"][-1]["wall"] for m in watched if m["type"] == "telemetry")
    assert latency[len(latency) // 2] < 0.1

    run_ended(operator, run_id, 40.0)
    listed = operator.get("/api/runs", params={"controller": "ff+fuzzy", "status": "completed"}).json()
    assert [r["id"] for r in listed["items"]] == [run_id], operator.get(f"/api/runs/{run_id}").text
    run = listed["items"][0]
    assert run["sample_count"] >= 0.999 * 25_000
    assert 1.0 < run["metrics"]["rms_error_deg"] < 10.0
    assert run["feed_payload_estimate"] is False and run["schedule"] is None  # the typed payload, fixed gains
    assert set(run["metrics"]["phases"]) == {"rest", "lift", "hold", "return", "final_rest"}
    detail = operator.get(f"/api/runs/{run_id}").json()
    changes = [e for e in detail["events"] if e["kind"] == "gain_change"]
    assert len(changes) == 1 and changes[0]["actor"] == "olga"
    assert changes[0]["data"]["changes"]["k_m"] == {"old": 0.5, "new": 1.0}
    assert 7.0 < changes[0]["t_s"] < 10.0
    csv = operator.get(f"/api/runs/{run_id}/telemetry", params={"format": "csv", "every": 10})
    assert csv.status_code == 200 and len(csv.text.splitlines()) == math.ceil(run["sample_count"] / 10) + 1
    compared = operator.get("/api/runs/compare", params={"ids": f"{run_id},{run_id}"}).json()
    assert [r["j"] for r in compared["runs"]] == [1.0, 1.0]  # J of eq 18 over a set of identical runs
    aligned = compared["runs"][0]
    assert aligned["t_s"][0] == pytest.approx(-5.0, abs=0.05)  # aligned on the start of the lift
    assert stop_server(server) == 0  # Ctrl-C stops everything cleanly


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_bad_input_is_refused_and_changes_nothing(server: Server):
    admin = server.client(server.token())
    operator = server.client(server.add_user(admin, "otto", "operator"))
    viewer = server.client(server.add_user(admin, "vera", "viewer"))
    before = operator.get("/api/status").json()

    def post_raw(path: str, body: str) -> int:
        return operator.post(path, content=body, headers={"content-type": "application/json"}).status_code

    assert post_raw("/api/runs", '{"payload_kg": NaN, "controller": "pid"}') == 422
    assert post_raw("/api/runs", '{"payload_kg": Infinity, "controller": "pid"}') == 422
    cases = [
        ({"payload_kg": 60, "controller": "pid"}, "payload_kg"),
        ({"payload_kg": 23, "controller": "pid", "gains": {"k_p": -1}}, "k_p"),
        ({"payload_kg": 23, "controller": "pid", "gains": {"g1": 0.4}}, "g1"),
        ({"payload_kg": 23, "controller": "nope"}, "controller"),
        ({"payload_kg": "heavy", "controller": "pid"}, "payload_kg"),
        ({"payload_kg": 23, "controller": "pid", "colour": "red"}, "colour"),
        (
            {"payload_kg": 23, "controller": "pid", "trajectory": {"kind": "lift-hold-return", "hold_angle_deg": 120}},
            "hold_angle_deg",
        ),
        (
            {"payload_kg": 23, "controller": "pid", "trajectory": {"kind": "lift-hold-return", "lift_s": 1}},
            "over the rig's limit of 30.0 deg/s",
        ),
        (  # a duration that vanishes when added to a time is no duration
            {"payload_kg": 0, "controller": "ff+pid", "trajectory": {"kind": "lift-hold-return", "lift_s": 1e-300}},
            "greater than or equal to 0.1",
        ),
        (  # a step is ramped, and 80 deg in the default 1 s ramp is over the rate limit
            {
                "payload_kg": 0,
                "controller": "pid",
                "trajectory": {"kind": "steps", "steps": [{"time_s": 1, "angle_deg": 90}], "duration_s": 5},
            },
            "peak rate 80.0 deg/s is over the rig's limit of 30.0 deg/s",
        ),
        ({"payload_kg": 45.5, "controller": "pid"}, "less than or equal to 45"),  # the rig's rating
        ({"payload_kg": 23, "controller": "pid", "gains": {"k_p": True}}, "k_p"),  # a boolean is not a gain
    ]
    for body, needle in cases:
        r = operator.post("/api/runs", json=body)
        assert r.status_code == 422, (body, r.text)
        assert needle in r.text
    r = operator.patch("/api/controller/gains", json={"gains": {"k_m": 99}})
    assert r.status_code == 422 and "k_m" in r.text
    assert operator.patch("/api/controller/gains", json={"gains": {}}).status_code == 422
    assert operator.post("/api/sim/payload", json={"payload_kg": -1}).status_code == 422
    assert operator.post("/api/lower", json={"rate_deg_s": 50}).status_code == 422
    crawl = operator.post("/api/lower", json={"rate_deg_s": 5e-324})  # 0 rad/s: a lowering that never ends
    assert crawl.status_code == 422 and crawl.json()["detail"][0]["loc"] == ["body", "rate_deg_s"]
    assert (
        operator.post("/api/runs", content=b"x" * 200_000, headers={"content-type": "application/json"}).status_code
        == 413
    )
    chunked = operator.post(  # no Content-Length: the body streams in, 10 MB of it
        "/api/runs", content=(b"x" * 100_000 for _ in range(100)), headers={"content-type": "application/json"}
    )
    assert chunked.status_code == 413
    assert operator.get("/api/runs", params={"until": "0.5"}).status_code == 422  # not a date
    assert operator.get("/api/runs", params={"since": "2026-12-12T02:26:09"}).status_code == 422  # no offset
    assert operator.get("/api/runs", params={"offset": 2**63}).status_code == 422
    assert operator.get(f"/api/runs/{2**63}").status_code == 422
    assert operator.get("/api/runs/compare", params={"ids": f"1,{2**63}"}).status_code == 422
    at_the_limit = {"kind": "lift-hold-return", "rest_angle_deg": 10, "hold_angle_deg": 80, "lift_s": 3.5}
    limit = operator.post("/api/trajectory/preview", json={"trajectory": at_the_limit})
    assert limit.status_code == 200 and limit.json()["peak_rate_deg_s"] == pytest.approx(20.0)  # inclusive
    preview = operator.post("/api/trajectory/preview", json={"trajectory": {"kind": "lift-hold-return"}}).json()
    assert preview["duration_s"] == 25.0 and preview["angle_deg"][150] == pytest.approx(45.0)
    assert (
        operator.post(
            "/api/trajectory/preview", json={"trajectory": {"kind": "steps", "duration_s": 5, "steps": []}}
        ).status_code
        == 422
    )
    after = operator.get("/api/status").json()
    assert after["seq"] == before["seq"] and after["gains"] == before["gains"]
    assert operator.get("/api/runs").json()["total"] == 0

    # roles: a viewer watches and may press STOP, nothing else
    assert viewer.post("/api/runs", json=RUN).status_code == 403
    assert viewer.patch("/api/controller/gains", json={"gains": {"k_m": 1.0}}).status_code == 403
    assert viewer.post("/api/users", json={"username": "x", "password": "12345678", "role": "admin"}).status_code == 403
    assert server.client().get("/api/status").status_code == 401
    assert viewer.post("/api/estop").status_code == 200
    # wrong state
    conflict = operator.post("/api/runs", json=RUN)
    assert conflict.status_code == 409 and "ESTOP" in conflict.text
    assert operator.get("/api/runs").json()["total"] == 0
    assert operator.post("/api/reset").status_code == 200
    assert operator.get("/api/status").json()["state"] == "IDLE"

    # every command is in the audit log with its outcome; only an admin reads it
    assert operator.get("/api/audit").status_code == 403
    log = admin.get("/api/audit").json()
    assert all(a["at"].endswith("Z") for a in log)  # UTC, and saying so
    outcomes = {(a["actor"], a["action"], a["outcome"]) for a in log}
    assert ("otto", "create_run", "invalid") in outcomes  # gains and bounds checked at the door, by the schema
    assert ("otto", "start_run", "refused") in outcomes  # refused by the control process in ESTOP
    assert ("vera", "estop", "applied") in outcomes
    assert ("otto", "reset", "applied") in outcomes
    assert ("-", "POST /api/runs", "invalid") in outcomes  # the 10 MB body, refused before anything read it
    assert ("vera", "create_run", "denied") in outcomes  # refused at the door: the wrong role


async def _first_message(url: str, origin: str | None = None, sign_in: dict | None = None) -> str:
    headers = {"Origin": origin} if origin else {}
    try:
        async with websockets.connect(url, additional_headers=headers) as ws:
            if sign_in is not None:
                await ws.send(json.dumps(sign_in))
            return json.loads(await ws.recv())["type"]
    except websockets.exceptions.InvalidStatus as exc:
        return f"refused {exc.response.status_code}"
    except websockets.exceptions.ConnectionClosed as exc:
        return f"closed {exc.rcvd.code if exc.rcvd else ''}"


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_websocket_needs_a_ticket_or_a_first_message_token_and_our_origin(server: Server):
    ws_url = server.url.replace("http", "ws") + "/ws/telemetry"
    token = server.token()
    host = server.url.removeprefix("http://")

    def attempt(url: str, origin: str | None = None, sign_in: dict | None = None) -> str:
        return asyncio.run(_first_message(url, origin, sign_in))

    assert attempt(ws_url).startswith(("refused", "closed"))
    assert attempt(f"{ws_url}?token={token}").startswith(("refused", "closed"))  # a token in the URL is ignored
    assert attempt(f"{ws_url}?ticket=forged").startswith(("refused", "closed"))
    assert attempt(ws_url, sign_in={"token": "forged"}).startswith(("refused", "closed"))
    assert attempt(telemetry_url(server, token), "http://evil.example").startswith(("refused", "closed"))
    ticketed = telemetry_url(server, token)
    assert attempt(ticketed, f"http://{host}") == "hello"
    assert attempt(ticketed, f"http://{host}").startswith(("refused", "closed"))  # a ticket is single-use
    assert attempt(ws_url, f"http://{host}", sign_in={"token": token}) == "hello"
    assert server.client().post("/api/ws-ticket").status_code == 401


@pytest.mark.timing
@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_a_client_that_does_not_read_delays_no_one(server: Server):
    token = server.token()
    url = telemetry_url(server, token, rate_hz=1000)
    fast_url = telemetry_url(server, token)

    async def scenario() -> int:
        async with websockets.connect(url, max_queue=1) as stalled:  # never read: its buffers fill
            await stalled.recv()
            fast = await _watch(fast_url, 4.0)
            return sum(len(m["samples"]) for m in fast if m["type"] == "telemetry")

    samples = asyncio.run(scenario())
    assert samples > 4.0 * 50 * 0.8
    status = server.client(token).get("/api/status").json()
    health = status["loop_health"]
    # the loop's own timing is bench_soak's figure; here only that the stalled client held nothing up: no
    # dropped samples, no trip, and no tick as late as a blocked write would make it (a generous bound:
    # on this 2-core machine under load the p99 reached 2.3 ms)
    assert health["dropped_by_reader"] == 0 and health["period_error_ms"]["p99"] < 10.0
    assert status["state"] == "IDLE", status["reason"]
