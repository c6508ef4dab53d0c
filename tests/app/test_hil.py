"""Hardware in the loop: `pamlab serve` with PAMLAB_DRIVER=modbus against `pamlab rig-emulator` in another
process on localhost, from the REST API.

Skipped until the control process builds its driver by name with make_driver(name, DriverConfig): the
driver and the emulator are tested on their own in tests/app/control/drivers and tests/app/rig.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import pytest

from app.rig.emulator_process import REPO, EmulatorProcess, start_emulator
from app.settings import Settings
from tests.app.conftest import Server, start_server, stop_server

RUN = {"payload_kg": 23, "controller": "ff+pid", "trajectory": {"kind": "lift-hold-return"}}
RATE_HZ = 500  # the Modbus rig's rate (docs/modbus.md); the simulator runs at it too for a like comparison
RUN_TIMEOUT_S = 120.0


def _not_wired() -> str | None:
    if "driver" not in Settings.model_fields:
        return "app.settings.Settings has no driver field"
    process = (REPO / "app/control/process.py").read_text()
    if "DriverConfig" not in process:
        return (
            "PAMLAB_DRIVER=modbus is not wired: app/control/process.py does not build its driver with "
            "make_driver(name, DriverConfig) yet"
        )
    return None


pytestmark = pytest.mark.skipif(_not_wired() is not None, reason=_not_wired() or "")


def _serve(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, name: str, driver: str, **env: str) -> Server:
    monkeypatch.setenv("PAMLAB_DRIVER", driver)
    monkeypatch.setenv("PAMLAB_CONTROL_RATE_HZ", str(RATE_HZ))
    monkeypatch.setenv("PAMLAB_RUNTIME_DIR", str(tmp_path / "run"))
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    return start_server(f"sqlite:///{tmp_path / f'{name}.db'}", tmp_path / f"{name}.log")


def _run_to_completion(server: Server) -> dict:
    client = server.client(server.token())
    run_id = client.post("/api/runs", json=RUN).json()["id"]
    give_up = time.monotonic() + RUN_TIMEOUT_S
    while time.monotonic() < give_up:
        run = client.get(f"/api/runs/{run_id}").json()
        if run["status"] not in ("pending", "running"):
            return run
        time.sleep(0.5)
    raise AssertionError(f"run {run_id} did not finish in {RUN_TIMEOUT_S} s")


@pytest.fixture
def emulator(tmp_path: Path):
    emu = start_emulator("--payload-kg", "23", log=tmp_path / "emulator.log")  # the person is in the rig
    yield emu
    emu.stop()


def test_a_23_kg_lift_hold_return_over_modbus_tracks_like_the_simulator(
    emulator: EmulatorProcess, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    hil = _serve(monkeypatch, tmp_path, "hil", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    try:
        run = _run_to_completion(hil)
    finally:
        stop_server(hil)
    sim = _serve(monkeypatch, tmp_path, "sim", "sim")
    try:
        reference = _run_to_completion(sim)
    finally:
        stop_server(sim)
    assert run["status"] == "completed", run
    assert run["sample_count"] == run["end_tick"] - run["start_tick"] + 1  # every tick's sample is stored
    rms, rms_sim = run["metrics"]["rms_error_deg"], reference["metrics"]["rms_error_deg"]
    assert math.isfinite(rms) and rms == pytest.approx(rms_sim, rel=0.10)


def test_a_second_serve_on_the_same_rig_is_refused_naming_the_holder(
    emulator: EmulatorProcess, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    first = _serve(monkeypatch, tmp_path, "first", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    try:
        with pytest.raises(RuntimeError, match=r"already driven by pid \d+"):
            _serve(monkeypatch, tmp_path, "second", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    finally:
        stop_server(first)


def test_the_emulator_killed_mid_run_faults_the_loop(
    emulator: EmulatorProcess, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
):
    hil = _serve(monkeypatch, tmp_path, "hil", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port))
    try:
        client = hil.client(hil.token())
        client.post("/api/runs", json=RUN).raise_for_status()
        time.sleep(7.0)  # into the lift
        emulator.kill()
        give_up = time.monotonic() + 10.0
        status: dict = {}
        while time.monotonic() < give_up:
            status = client.get("/api/status").json()
            if status.get("state") == "FAULT":
                break
            time.sleep(0.05)
        assert status.get("state") == "FAULT", status
        assert status["driver"]["link"] == "down"
    finally:
        stop_server(hil)
