"""Hardware in the loop: `pamlab serve` with PAMLAB_DRIVER=modbus against `pamlab rig-emulator` in another
process on localhost, from the REST API.

The driver and the emulator are tested on their own in tests/app/control/drivers and tests/app/rig.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from app.rig.emulator_process import EmulatorProcess, start_emulator
from app.services.control import PENDING_REASON
from tests.app.conftest import Server, start_server, stop_server
from tests.support.wait import run_ended

# the paper's 5-s lift under FF + PID rings around its ramp at up to 57 deg/s (issue 23): admission refuses
# it (docs/admission.md); an 8-s lift and return stay within the 30-deg/s limit. Rests and hold are
# shortened to what the comparison needs (21 s in all, not 31)
TRAJECTORY = {"kind": "lift-hold-return", "lift_s": 8, "return_s": 8, "rest_s": 1, "hold_s": 3, "final_rest_s": 1}
RUN = {"payload_kg": 23, "controller": "ff+pid", "trajectory": TRAJECTORY}
RATE_HZ = 500  # the Modbus rig's rate (docs/modbus.md); the simulator runs at it too for a like comparison
RUN_TIMEOUT_S = 120.0


def _serve(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, name: str, driver: str, **env: str) -> Server:
    monkeypatch.setenv("PAMLAB_DRIVER", driver)
    monkeypatch.setenv("PAMLAB_CONTROL_RATE_HZ", str(RATE_HZ))
    monkeypatch.setenv("PAMLAB_RUNTIME_DIR", str(tmp_path / "run"))
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    server = start_server(f"sqlite:///{tmp_path / f'{name}.db'}", tmp_path / f"{name}.log")
    if driver != "sim":
        started_latched(server)
    return server


def started_latched(server: Server) -> None:
    """A fresh service on a rig begins in HOLD (it cannot know what the arm did while no loop drove it),
    and moves only after a reset."""
    client = server.client(server.token())
    status = client.get("/api/status").json()
    assert status["state"] == "HOLD" and "started on a rig" in status["reason"], status
    assert client.post("/api/runs", json=RUN).status_code == 409
    assert client.post("/api/reset").status_code == 200, client.get("/api/status").json()


def _run_to_completion(server: Server) -> dict:
    client = server.client(server.token())
    started = client.post("/api/runs", json=RUN)
    assert started.status_code == 201, started.text
    return run_ended(client, started.json()["id"], RUN_TIMEOUT_S)


@pytest.fixture
def emulator(tmp_path: Path):
    emu = start_emulator("--payload-kg", "23", log=tmp_path / "emulator.log")  # the person is in the rig
    yield emu
    emu.stop()


# This machine's virtual CPUs stall now and then for up to ~170 ms (a plain SCHED_FIFO sleeper sees it, a few
# times a minute): one process then runs while the other is frozen. A rig's PLC and PC do not, and there the
# faults below are right; for the 25-s comparison the link is given room for them: stale reads for 200 ms
# and a device watchdog of 250 ms. The fault tests further down keep the real limits. (The over-speed check
# needs no room: it times the angle's change by the device's sample clock, which a stall does not fool.)
STALL_ROOM = {"PAMLAB_STALE_READS": "100"}


@pytest.mark.timing  # the tracking of a loop over TCP carries its scheduling
def test_a_23_kg_lift_hold_return_over_modbus_tracks_like_the_simulator(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    emulator = start_emulator("--payload-kg", "23", "--watchdog-ms", "250", log=tmp_path / "emulator.log")
    try:
        hil = _serve(monkeypatch, tmp_path, "hil", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port), **STALL_ROOM)
        try:
            run = _run_to_completion(hil)
            # the simulator's figures for the same run: its replay on the emulator's plant (paper-sim), the
            # simulator's own code path at the loop's 500 Hz (app/services/replay.py), with the same
            # trajectory, payload, controller and gains
            replay = {"controller": RUN["controller"], "model": {"name": "paper-sim"}}
            made = hil.client(hil.token()).post(f"/api/runs/{run['id']}/replay", json=replay)
        finally:
            stop_server(hil)
    finally:
        emulator.stop()
    assert run["status"] == "completed", run
    assert run["sample_count"] == run["end_tick"] - run["start_tick"] + 1  # every tick's sample is stored
    assert made.status_code == 201, made.text
    reference = made.json()
    assert reference["status"] == "completed" and abs(reference["sample_count"] - run["sample_count"]) <= 1
    rms, rms_sim = run["metrics"]["rms_error_deg"], reference["metrics"]["rms_error_deg"]
    assert math.isfinite(rms) and rms == pytest.approx(rms_sim, rel=0.10), (rms, rms_sim)


# not `timing`: the refusal is the rig's holder record, whoever is scheduled when (the second start's
# warm-up before it is most of this test's time)
def test_a_second_serve_on_the_same_rig_is_refused_naming_the_holder(
    emulator: EmulatorProcess, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    first = _serve(monkeypatch, tmp_path, "first", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    try:
        with pytest.raises(RuntimeError, match=r"already driven by pid \d+"):
            _serve(monkeypatch, tmp_path, "second", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    finally:
        stop_server(first)


# not `timing`: a killed emulator is a lost link (or, first, stale reads): FAULT, however late it is seen
def test_the_emulator_killed_mid_run_faults_the_loop(
    emulator: EmulatorProcess, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    hil = _serve(monkeypatch, tmp_path, "hil", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    try:
        client = hil.client(hil.token())
        started = client.post("/api/runs", json=RUN)
        assert started.status_code == 201, started.text
        time.sleep(3.0)  # 2 s into the lift
        emulator.kill()
        give_up = time.monotonic() + 10.0
        status: dict = {}
        while time.monotonic() < give_up:
            status = client.get("/api/status").json()
            if status.get("state") == "FAULT" and status["driver"].get("link") == "down":
                break  # the reads go stale first (the trip), the socket's loss shows a few ticks later
            time.sleep(0.05)
        assert status.get("state") == "FAULT", status
        assert status["driver"]["link"] == "down", status
    finally:
        stop_server(hil)


def _fault_after(hil: Server, emulator: EmulatorProcess, **faults: object) -> tuple[dict, float]:
    client = hil.client(hil.token())
    started = client.post("/api/runs", json=RUN)
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    time.sleep(3.0)  # 2 s into the lift
    emulator.faults(**faults)
    injected = time.monotonic()
    give_up = injected + 10.0
    status: dict = {}
    while time.monotonic() < give_up:
        status = client.get("/api/status").json()
        if status.get("state") == "FAULT":
            break
        time.sleep(0.05)
    after_s = time.monotonic() - injected
    # the state shows from the ring at once; its reason comes with the state event, a moment later
    while status.get("reason") == PENDING_REASON and time.monotonic() < give_up:
        time.sleep(0.05)
        status = client.get("/api/status").json()
    # the run's row is ended by the recorder when the loop's run_ended event reaches it, a moment after the
    # state shows in the telemetry that status reads
    run = client.get(f"/api/runs/{run_id}").json()
    while run["status"] == "running" and time.monotonic() < give_up:
        time.sleep(0.05)
        run = client.get(f"/api/runs/{run_id}").json()
    return {"status": status, "run": run}, after_s


@pytest.mark.timing  # within 2 s of the fault
@pytest.mark.parametrize(
    "faults, reason",
    [
        ({"latency_ms": 5.0}, "sensor stale"),  # 5 ms of link latency at a 2-ms tick: every read is late
        ({"frozen": True}, "sensor stale"),  # the device's sample counter stops
    ],
)
def test_a_late_or_frozen_rig_trips_fault_clearly_never_silently(
    faults: dict, reason: str, emulator: EmulatorProcess, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    hil = _serve(monkeypatch, tmp_path, "hil", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    try:
        seen, after_s = _fault_after(hil, emulator, **faults)
    finally:
        stop_server(hil)
    status, run = seen["status"], seen["run"]
    assert status["state"] == "FAULT" and reason in status["reason"]
    assert after_s < 2.0  # 10 stale reads are 20 ms; the rest is this polling on a loaded machine
    assert status["driver"]["stale_reads"] >= 10
    assert run["status"] == "failed" and reason in run["status_reason"]
