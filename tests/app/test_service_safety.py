"""The running service under the faults a rig PC sees: a stalled web process, a killed control process,
a viewer pulling a long export, a panel that goes away, a client that never reads."""

from __future__ import annotations

import json
import os
import signal
import socket
import time

import httpx
import numpy as np
import pytest
from sqlalchemy import create_engine
from sqlalchemy.orm import Session

from app.control.shared.ring import INDEX, TelemetryRing
from app.control.shared.safety import State
from app.db import models as m
from app.services.control import PENDING_REASON
from app.services.recorder import chunk
from tests.app.conftest import Server
from tests.support.wait import wait_for

# the paper's 5-s lift under FF + PID rings around its ramp at up to 57 deg/s (issue 23): admission refuses
# it (docs/admission.md); an 8-s lift and return stay within the 30-deg/s limit
RUN = {"payload_kg": 23, "controller": "ff+pid", "trajectory": {"kind": "lift-hold-return", "lift_s": 8, "return_s": 8}}
pytestmark = [pytest.mark.timing, pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)]


def test_a_web_process_stopped_for_2_s_holds_within_the_bound_and_stays_held(server: Server):
    operator = server.client(server.token())
    operator.post("/api/runs", json=RUN).raise_for_status()
    ring = TelemetryRing(operator.get("/api/status").json()["telemetry_ring"])
    time.sleep(6.0)  # into the lift
    ring.read_new()
    stopped_at = time.time()
    os.kill(server.process.pid, signal.SIGSTOP)
    time.sleep(2.0)
    os.kill(server.process.pid, signal.SIGCONT)
    rows = ring.read_new().rows
    ring.close()
    wall, state = rows[:, INDEX["wall"]], rows[:, INDEX["state"]]
    held = np.nonzero((wall >= stopped_at) & (state == State.HOLD))[0]
    seen = {State(int(k)).name for k in np.unique(state[wall >= stopped_at])}
    assert held.size, f"never held: states {seen}, {len(rows)} rows, {operator.get('/api/status').json()['reason']}"
    delay = wall[held[0]] - stopped_at
    assert 0.9 < delay < 1.6  # the 1-s bound, counted in loop ticks; generous above for a loaded machine
    assert np.all(state[held[0] :] == State.HOLD) and np.all(rows[held[0] :, INDEX["u"]] == 0.0)
    # the state is the loop's own at once; the reason comes with the HOLD event, which the resumed web
    # process reads a moment later; until then the status says so, never the RUNNING state's reason
    first = operator.get("/api/status").json()
    assert first["state"] == "HOLD"
    assert "heartbeat lost" in first["reason"] or first["reason"] == PENDING_REASON, first

    def held_for_the_heartbeat() -> dict | None:
        s = operator.get("/api/status").json()
        return s if "heartbeat lost" in (s["reason"] or "") else None

    status = wait_for(held_for_the_heartbeat, 2.0)
    assert status["state"] == "HOLD", status


def test_kill_9_of_the_control_process_aborts_the_run_and_restarts_it_in_hold(server: Server):
    operator = server.client(server.token())
    run_id = operator.post("/api/runs", json=RUN).json()["id"]
    time.sleep(7.0)  # into the lift: the arm is up
    before = operator.get("/api/status").json()
    pid = before["control_pid"]
    killed = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    down = wait_for(lambda: (s := operator.get("/api/status").json())["state"] == "FAULT" and s, 5.0)
    assert time.monotonic() - killed < 1.0 + 0.5  # seen at once (polling adds its own period)
    assert not down["control_alive"] and "died" in down["reason"]
    health = httpx.get(f"{server.url}/api/health")
    assert health.status_code == 503 and not health.json()["parts"]["control_process"]["ok"]
    restarted = wait_for(lambda: (s := operator.get("/api/status").json())["control_alive"] and s, 10.0, 0.1)
    assert time.monotonic() - killed < 10.0
    assert restarted["state"] == "HOLD" and restarted["control_pid"] != pid
    # the simulated arm outlives its control process, as a real one would: not put back at rest (10 deg)
    assert before["angle_deg"] > 20.0
    assert abs(restarted["angle_deg"] - before["angle_deg"]) < 8.0, (before["angle_deg"], restarted["angle_deg"])
    assert restarted["driver"]["resumed"] is True
    run = wait_for(lambda: (r := operator.get(f"/api/runs/{run_id}").json())["status"] == "aborted" and r, 5.0)
    assert run["sample_count"] > 6500 and "died" in run["status_reason"]
    assert run["sample_count"] == run["end_tick"] - run["start_tick"] + 1  # every sample up to the death
    # the fresh process does not move until told: reset, then a run starts as before
    time.sleep(1.0)
    assert operator.get("/api/status").json()["state"] == "HOLD"
    assert operator.post("/api/reset").status_code == 200
    # the arm is still up where it was held: a run starts from there through a positioning ramp
    assert operator.post("/api/runs", json=RUN).status_code == 409
    assert operator.post("/api/runs", json={**RUN, "position_rate_deg_s": 10.0}).status_code == 201
    events = [
        e["kind"] for e in httpx.get(f"{server.url}/api/runs/{run_id}", headers=operator.headers).json()["events"]
    ]
    assert "control_lost" in events
    ended = [e for e in operator.get(f"/api/runs/{run_id}").json()["events"] if e["kind"] == "run_ended"]
    assert ended and ended[-1]["data"]["driver"]["name"] == "sim", ended  # every run end names its driver


def test_a_viewer_downloading_long_exports_changes_nothing_in_a_run(server: Server):
    admin = server.client(server.token())
    viewer = server.client(server.add_user(admin, "vic", "viewer"))
    long_id = _stored_run(server, samples=60_000)
    # the lift, hold and return under the downloads; rests and hold of 1 s (19 s, not 31): the run's
    # record is what is checked, not its figures
    short = {**RUN["trajectory"], "rest_s": 1, "hold_s": 1, "final_rest_s": 1}
    run_id = admin.post("/api/runs", json={**RUN, "trajectory": short}).json()["id"]
    for k in range(10):
        fmt = "json" if k % 2 == 0 else "csv"
        r = viewer.get(f"/api/runs/{long_id}/telemetry", params={"format": fmt}, timeout=60.0)
        assert r.status_code == 200
        if fmt == "json":
            assert len(r.json()["columns"]["t_s"]) == 60_000
        else:
            assert r.text.count("\n") == 60_001
    run = wait_for(lambda: (r := admin.get(f"/api/runs/{run_id}").json())["status"] != "running" and r, 40.0, 0.2)
    assert run["status"] == "completed", run["status_reason"]
    assert run["sample_count"] == run["end_tick"] - run["start_tick"] + 1  # no gap
    states = {e["data"].get("new") for e in run["events"] if e["kind"] == "state"}
    assert "HOLD" not in states


def test_a_panel_run_holds_when_the_panel_is_gone(server: Server):
    from websockets.sync.client import connect

    token = server.token()
    operator = server.client(token)
    ticket = operator.post("/api/ws-ticket").json()["ticket"]
    ws = connect(f"ws://127.0.0.1:{server.url.rsplit(':', 1)[1]}/ws/telemetry?ticket={ticket}&rate_hz=5")
    hello = json.loads(ws.recv())
    run_id = operator.post("/api/runs", json={**RUN, "presence_session": hello["session_id"]}).json()["id"]
    time.sleep(2.5)
    assert operator.get("/api/status").json()["state"] == "RUNNING"  # present: it runs
    gone = time.monotonic()
    ws.socket.shutdown(socket.SHUT_RDWR)  # the tab is closed, the cable pulled: no goodbye
    ws.socket.close()
    held = wait_for(lambda: (s := operator.get("/api/status").json())["state"] == "HOLD" and s, 6.0)
    assert 1.9 < time.monotonic() - gone < 4.0, held  # the 2-s presence timeout
    # its reason comes with the HOLD event, which may reach the web process a moment after the state
    held = wait_for(lambda: (s := operator.get("/api/status").json())["reason"] != PENDING_REASON and s, 2.0)
    assert held["state"] == "HOLD" and "presence lost" in held["reason"], held
    run = wait_for(lambda: (r := operator.get(f"/api/runs/{run_id}").json())["status"] == "stopped" and r, 5.0)
    assert "presence lost" in run["status_reason"]


def test_a_websocket_client_that_never_reads_is_closed(server: Server):
    ticket = server.client(server.token()).post("/api/ws-ticket").json()["ticket"]
    port = int(server.url.rsplit(":", 1)[1])
    lazy = socket.socket()
    lazy.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    lazy.connect(("127.0.0.1", port))
    lazy.sendall(
        (
            f"GET /ws/telemetry?ticket={ticket}&rate_hz=1000 HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n"
            "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    assert b"101" in lazy.recv(64)
    closed = wait_for(
        lambda: httpx.get(f"{server.url}/api/health").json()["websocket"]["slow_clients_closed"] >= 1, 60.0, 0.5
    )
    assert closed
    lazy.close()
    assert httpx.get(f"{server.url}/api/health").json()["ok"]


def test_estop_needs_no_database_lookup_of_its_user(server: Server):
    admin = server.client(server.token())
    viewer = server.client(server.add_user(admin, "gone", "viewer"))
    assert admin.delete("/api/users/gone").status_code == 204
    assert viewer.get("/api/status").status_code == 401  # every other route looks the user up ...
    r = viewer.post("/api/estop")  # ... the e-stop trusts the token's signature and role alone
    assert r.status_code == 200
    assert admin.get("/api/status").json()["state"] == "ESTOP"
    audit = wait_for(lambda: [a for a in admin.get("/api/audit").json() if a["action"] == "estop"], 5.0, 0.1)
    assert audit[0]["actor"] == "gone" and audit[0]["outcome"] == "applied"


def _stored_run(server: Server, samples: int) -> int:
    """A finished run of `samples` ticks, stored as the recorder stores one."""
    engine = create_engine(server.database_url)
    rows = np.zeros((samples, len(INDEX)))
    rows[:, INDEX["tick"]] = np.arange(samples)
    rows[:, INDEX["t"]] = np.arange(samples) * 1e-3
    rows[:, INDEX["wall"]] = 1.8e9 + np.arange(samples) * 1e-3
    rows[:, INDEX["theta"]] = np.radians(10.0 + 70.0 * np.sin(np.arange(samples) * 1e-3))
    with Session(engine) as session, session.begin():
        run = m.Run(
            status="completed",
            operator="admin",
            controller="pid",
            gains={},
            trajectory={"kind": "lift-hold-return"},
            payload_kg=0.0,
            sample_count=samples,
            start_tick=0,
            end_tick=samples - 1,
        )
        session.add(run)
        session.flush()
        for start in range(0, samples, 10_000):
            session.add(chunk(run.id, rows[start : start + 10_000]))
        run_id = run.id
    engine.dispose()
    return run_id
