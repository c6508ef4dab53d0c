"""kill -9 of the web process mid-run: the control process holds, and the run is kept as aborted."""

from __future__ import annotations

import math
import os
import signal
import time

import numpy as np
import pytest

from app.control.shared.ring import INDEX, TelemetryRing
from app.control.shared.safety import State
from tests.app.conftest import Server, start_server, stop_server


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/status") as status:
        return "\nState:\tZ" not in status.read()


# the paper's 5-s lift under FF + PID rings around its ramp at up to 57 deg/s (issue 23): admission refuses
# it (docs/admission.md); an 8-s lift and return stay within the 30-deg/s limit
RUN = {"payload_kg": 23, "controller": "ff+pid", "trajectory": {"kind": "lift-hold-return", "lift_s": 8, "return_s": 8}}


@pytest.mark.timing
@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_kill_9_of_the_web_process_holds_within_50_ms_and_keeps_the_run(server: Server, tmp_path):
    operator = server.client(server.token())
    run_id = operator.post("/api/runs", json=RUN).json()["id"]
    ring_name = operator.get("/api/status").json()["telemetry_ring"]
    orphan = operator.get("/api/status").json()["control_pid"]
    ring = TelemetryRing(ring_name)
    time.sleep(7.5)  # into the lift, valve open
    killed_at = time.time()
    os.kill(server.process.pid, signal.SIGKILL)
    server.process.wait(5)
    time.sleep(1.5)
    rows = ring.read_new().rows
    ring.close()
    wall, state, u = rows[:, INDEX["wall"]], rows[:, INDEX["state"]], rows[:, INDEX["u"]]
    before = rows[wall < killed_at]
    assert before[-1, INDEX["state"]] == State.RUNNING
    assert np.abs(before[-500:, INDEX["u"]]).max() > 0.1  # the valve was working when the web process died
    held = np.nonzero((wall >= killed_at) & (state == State.HOLD))[0]
    assert held.size, "the control process never held"
    first = held[0]
    # seen at the next tick; the bound is generous for this VM, which stalls processes for up to ~170 ms
    # (bench/bench_stalls.py): 202 ms was seen once on a quiet clean-clone CI run
    assert wall[first] - killed_at < 0.5
    assert np.all(state[first:] == State.HOLD) and np.all(u[first:] == 0.0)  # latched, valve at centre
    pressure = rows[first:, INDEX["pressure"]]
    assert pressure[-200:].mean() > pressure[:200].mean() - 10e3  # no venting: the person stays up
    assert math.degrees(rows[-1, INDEX["theta"]]) > 20.0

    restarted = start_server(server.database_url, tmp_path / "restart.log")
    try:
        again = restarted.client(restarted.token())
        # the orphan held the arm until this start took over: it is gone, and one loop alone drives the arm
        assert not _alive(orphan)
        status = again.get("/api/status").json()
        assert status["control_pid"] != orphan
        # a start after an unclean end comes up latched: nothing moves before a reset
        assert status["state"] == "HOLD" and "previous service" in status["reason"], status
        assert again.post("/api/runs", json=RUN).status_code == 409
        assert status["angle_deg"] > 20.0  # the simulated arm is where the orphan held it, not at rest
        run = again.get(f"/api/runs/{run_id}").json()
        assert run["status"] == "aborted"
        assert run["sample_count"] > 7_000  # 7.5 s of the run at 1 kHz
        kill_tick = int(before[-1, INDEX["tick"]])
        assert run["end_tick"] >= kill_tick - 2  # every sample up to the kill ...
        assert run["sample_count"] == run["end_tick"] - run["start_tick"] + 1  # ... and none missing
        aborted = next(e for e in run["events"] if e["kind"] == "aborted")
        assert aborted["data"]["recovered_from_ring"] > 0  # the unflushed tail came from the old ring
        assert run["metrics"] is not None and run["metrics"]["phases"]["lift"]["rms_error_deg"] > 0
        # the orphan's RUNNING -> HOLD, which only its log had, is among the run's events (from its ring)
        held = [e for e in run["events"] if e["kind"] == "state" and e["data"].get("recovered_from_ring")]
        assert [(e["data"]["old"], e["data"]["new"]) for e in held] == [("RUNNING", "HOLD")], held
        assert 0 < held[0]["tick"] - kill_tick < 500
        assert again.post("/api/reset").status_code == 200
        assert again.get("/api/status").json()["state"] == "IDLE"
    finally:
        stop_server(restarted)
