"""The cascade over Modbus (issue 23): `pamlab serve` with PAMLAB_DRIVER=modbus against `pamlab rig-emulator`
runs the default lift-hold-return with the simulator's RMS (pamcore.sim at the rig's 500 Hz, the emulator's
plant) within 10 %. Measured at 0 kg: RMS 0.99 deg both; omega 12.6 against 7.4 and the hold's (low-passed)
peak-to-peak 0.26 against 0.19 deg, not within 10 %: printed, not asserted (docs/model.md section 9)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from app.rig.emulator_process import start_emulator
from pamcore.controllers import make_controller
from pamcore.metrics import CURVATURE_CUTOFF_HZ, score, smooth
from pamcore.plant import plant_preset
from pamcore.sim import simulate
from pamcore.trajectory import lift_hold_return
from tests.app.conftest import Server, stop_server
from tests.app.test_hil import RATE_HZ, RUN_TIMEOUT_S, STALL_ROOM, _serve
from tests.support.wait import run_ended

pytestmark = pytest.mark.timing

HOLD_WINDOW_S = 3.0


def _run_to_completion(server: Server, spec: dict) -> dict:
    client = server.client(server.token())
    started = client.post("/api/runs", json=spec)
    assert started.status_code == 201, started.text
    return run_ended(client, started.json()["id"], RUN_TIMEOUT_S)


def _figures(t: np.ndarray, theta_d: np.ndarray, theta_m: np.ndarray) -> dict[str, float]:
    """RMS and omega as a run is scored; the hold's peak-to-peak over its last 3 s on the measured angle's
    5-Hz zero-phase low-pass (a rig has no other angle; unfiltered, the sensor's 0.15-deg steps and
    0.1-deg noise are most of it)."""
    tr = lift_hold_return()
    m = score(t, theta_d, theta_m, tr.phases, CURVATURE_CUTOFF_HZ).overall
    end = tr.phase("hold").end_s
    window = (t >= end - HOLD_WINDOW_S) & (t < end)
    low = smooth(theta_m, float(t[1] - t[0]), CURVATURE_CUTOFF_HZ)
    return {"rms": m.rms_error_deg, "omega": m.omega, "hold_pp": math.degrees(float(np.ptp(low[window])))}


@pytest.mark.parametrize("payload_kg", [0.0])
def test_the_cascade_over_modbus_tracks_with_the_simulator_s_rms(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, payload_kg: float
):
    run_spec = {"payload_kg": payload_kg, "controller": "cascade", "trajectory": {"kind": "lift-hold-return"}}
    emulator = start_emulator("--payload-kg", str(payload_kg), "--watchdog-ms", "250", log=tmp_path / "emulator.log")
    try:
        hil = _serve(monkeypatch, tmp_path, "hil", "modbus", PAMLAB_MODBUS_PORT=str(emulator.port), **STALL_ROOM)
        try:
            run = _run_to_completion(hil, run_spec)
            columns = hil.client(hil.token()).get(f"/api/runs/{run['id']}/telemetry").json()["columns"]
        finally:
            stop_server(hil)
    finally:
        emulator.stop()
    assert run["status"] == "completed", run
    t = np.asarray(columns["t_s"], dtype=float)  # from the run's start
    desired, measured = (np.radians(np.asarray(columns[k], dtype=float)) for k in ("angle_desired_deg", "angle_deg"))
    rig = _figures(t, desired, measured)
    sim = simulate(
        make_controller("cascade"), lift_hold_return(), payload_kg, plant=plant_preset("paper-sim"), dt=1.0 / RATE_HZ
    )
    model = _figures(sim.t, sim.theta_desired, sim.theta_measured)
    print(f"{payload_kg:g} kg: rig {rig}, simulator {model}")
    assert rig["rms"] == pytest.approx(model["rms"], rel=0.10)
    assert rig["hold_pp"] < 0.5  # the hold bound, on the rig too
