"""`pamlab serve` on the Modbus driver while the emulated rig is restarted under it, from the REST API: the run
it cuts off is `aborted` with the driver's figures, and the first reset after it takes (issue 19, 22-23); the
device's own SENSOR_FAULT fails a run, and a reset takes once its cause has gone (26)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from app.rig.emulator_process import start_emulator
from tests.app.conftest import start_server, stop_server
from tests.app.test_hil import started_latched

# the paper's 5-s lift under FF + PID rings around its ramp at up to 57 deg/s (issue 23): admission refuses
# it (docs/admission.md); an 8-s lift and return stay within the 30-deg/s limit
RUN = {"payload_kg": 23, "controller": "ff+pid", "trajectory": {"kind": "lift-hold-return", "lift_s": 8, "return_s": 8}}

pytestmark = pytest.mark.timing


def _until(predicate, timeout_s: float = 20.0):
    give_up = time.monotonic() + timeout_s
    while time.monotonic() < give_up:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"not within {timeout_s} s")


def test_a_rig_restart_aborts_the_run_a_device_fault_fails_one_and_the_first_reset_takes(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    emulator = start_emulator("--payload-kg", "23", "--watchdog-ms", "250", log=tmp_path / "emulator.log")
    port = emulator.port
    monkeypatch.setenv("PAMLAB_DRIVER", "modbus")
    monkeypatch.setenv("PAMLAB_CONTROL_RATE_HZ", "500")
    monkeypatch.setenv("PAMLAB_RUNTIME_DIR", str(tmp_path / "run"))
    monkeypatch.setenv("PAMLAB_MODBUS_PORT", str(port))
    monkeypatch.setenv("PAMLAB_STALE_READS", "100")  # this machine's stalls are not what is tested here
    try:
        server = start_server(f"sqlite:///{tmp_path / 'hil.db'}", tmp_path / "hil.log")
    except BaseException:
        emulator.stop()
        raise
    try:
        started_latched(server)
        client = server.client(server.token())
        client.post("/api/reset")  # a service on a rig starts latched in HOLD (issue 19, 24); on main before it, IDLE
        started = client.post("/api/runs", json=RUN)
        assert started.status_code == 201, started.text
        run_id = started.json()["id"]
        _until(lambda: client.get(f"/api/runs/{run_id}").json()["status"] == "running")
        emulator.stop()  # the rig restarts: its connection closes ...
        emulator = start_emulator("--port", str(port), "--payload-kg", "23", log=tmp_path / "emulator.log")
        run = _until(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] != "running" and r)
        assert run["status"] == "aborted", run
        assert "link" in run["status_reason"], run
        ended = [e for e in client.get(f"/api/runs/{run_id}").json()["events"] if e["kind"] == "run_ended"]
        assert ended and "stale_reads" in ended[-1]["data"]["during_run"], ended
        assert ended[-1]["data"]["driver"]["name"] == "modbus"
        assert client.get("/api/status").json()["state"] == "FAULT"
        # ... and is back: the first reset reconnects, reads a fresh sample and takes
        reset = client.post("/api/reset")
        assert reset.status_code == 200, reset.text
        status = client.get("/api/status").json()
        assert status["state"] == "IDLE", status
        # the reset's own report of the link (the once-a-second one may come later)
        assert _until(lambda: client.get("/api/status").json()["driver"]["link"] == "up", 1.0)

        # the device's own fault bit: the run fails naming it, and a reset takes only once its cause has gone
        started = client.post("/api/runs", json=RUN)
        assert started.status_code == 201, started.text
        run_id = started.json()["id"]
        _until(lambda: client.get(f"/api/runs/{run_id}").json()["status"] == "running")
        emulator.faults(sensor_fault=True)
        run = _until(lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] != "running" and r)
        assert run["status"] == "failed" and "SENSOR_FAULT" in run["status_reason"], run
        refused = client.post("/api/reset")
        assert refused.status_code == 409 and "fault remains" in refused.text, refused.text
        emulator.faults(sensor_fault=False)
        assert client.post("/api/reset").status_code == 200
        assert client.get("/api/status").json()["state"] == "IDLE"
    finally:
        stop_server(server)
        emulator.stop()
