"""The cascade over Modbus (issue 23): `pamlab serve` with PAMLAB_DRIVER=modbus against `pamlab rig-emulator`
runs the default lift-hold-return with the simulator's RMS within 10 %, its omega within 10 % of the range
the simulator's noise realisations span, and its hold within one sensor step (0.15 deg) of the simulator's
(a tenth of the hold's 0.1-deg peak-to-peak is below what the rig's angle resolves).

The simulator is pamcore.sim at the rig's 500 Hz on the emulator's plant with one tick more dead time, the
link's: the rig's omega matches it, not the plant's own delay (0 kg: rig 5.33-5.61 against 5.42 with the
tick, 5.16 without; 45 kg: 7.00-7.63 against 6.74 and 6.14). Its figures are the mean over five noise
realisations. Omega alone moves 10-15 % from one realisation to the next (4.85-5.67 at 0 kg), as much as the
issue's bound, and the rig's run is one more: against the mean, two runs in six of the rig's at 45 kg were
more than 10 % off, so omega is held to the simulator's own spread widened by 10 %.
With the inner loop's old 30 1/s and 40 Hz the rig's omega was 12.6 against 7.4: the link's dead time made
the arm ring (docs/model.md section 9).

The same runs carry issue 19's payload estimate end to end over the TCP link: the service is started with
the holds file `pamlab rig-emulator --write-payload-holds` measures (PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE), and
the estimate at the end of the hold is within 2 kg of the emulated payload, its sigma covering the error.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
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


SENSOR_STEP_DEG = 0.15
SIMULATOR_SEEDS = (0, 1, 2, 3, 4)


@pytest.fixture(scope="module")
def holds_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("holds") / "holds.json"
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "rig-emulator", "--plant", "paper-sim", "--write-payload-holds", str(path)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return path


@pytest.mark.parametrize("payload_kg", [0.0, 45.0])
def test_the_cascade_over_modbus_tracks_with_the_simulator_s_rms(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, holds_file: Path, payload_kg: float
):
    run_spec = {"payload_kg": payload_kg, "controller": "cascade", "trajectory": {"kind": "lift-hold-return"}}
    emulator = start_emulator("--payload-kg", str(payload_kg), "--watchdog-ms", "250", log=tmp_path / "emulator.log")
    try:
        hil = _serve(
            monkeypatch,
            tmp_path,
            "hil",
            "modbus",
            PAMLAB_MODBUS_PORT=str(emulator.port),
            PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE=str(holds_file),
            **STALL_ROOM,
        )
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
    # the link's tick of dead time on top of the plant's own valve delay (see the module's docstring)
    plant = plant_preset("paper-sim")
    linked = dataclasses.replace(plant, valve_delay_s=plant.valve_delay_s + 1.0 / RATE_HZ)
    sims = [
        simulate(make_controller("cascade"), lift_hold_return(), payload_kg, plant=linked, dt=1.0 / RATE_HZ, seed=seed)
        for seed in SIMULATOR_SEEDS
    ]
    figures = [_figures(sim.t, sim.theta_desired, sim.theta_measured) for sim in sims]
    model = {key: float(np.mean([f[key] for f in figures])) for key in figures[0]}
    print(f"{payload_kg:g} kg: rig {rig}, simulator {model}")
    assert rig["rms"] == pytest.approx(model["rms"], rel=0.10)
    omegas = [f["omega"] for f in figures]
    assert 0.9 * min(omegas) <= rig["omega"] <= 1.1 * max(omegas), omegas
    assert rig["hold_pp"] == pytest.approx(model["hold_pp"], abs=SENSOR_STEP_DEG)
    assert rig["hold_pp"] < 0.5  # the hold bound, on the rig too
    # the payload estimate, calibrated on the emulator's holds, at the hold's end (issue 19, item 32)
    end = int(np.searchsorted(t, lift_hold_return().phase("hold").end_s)) - 1
    estimate = float(columns["payload_estimate_kg"][end])
    sigma = float(columns["payload_estimate_sigma_kg"][end])
    print(f"{payload_kg:g} kg: estimate {estimate:.2f} kg, sigma {sigma:.2f} kg")
    assert abs(estimate - payload_kg) <= 2.0
    assert abs(estimate - payload_kg) <= 2.0 * sigma
