"""The payload estimate on a Modbus rig: calibrated on holds at known payloads (app/rig/payload_holds.py),
measured on the emulator's plant at the Modbus rate; before, such a rig had only the uncalibrated balance."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.control.drivers.modbus import DEFAULT_RATE_HZ, ModbusSettings, capabilities
from app.control.proc.adaptive import rig_estimator_params
from app.rig import registers as r
from app.rig.payload_holds import HoldsError, load_holds
from pamcore.controllers import make_controller
from pamcore.payload_estimate import EstimatorParams, PayloadEstimator
from pamcore.plant import default_plant, nominal_model
from pamcore.sim import simulate
from pamcore.trajectory import lift_hold_return

DT = 1.0 / DEFAULT_RATE_HZ
LONG = lift_hold_return(hold_s=10.0)
HOLD = LONG.phase("hold")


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


def _errors(params: EstimatorParams, payloads: list[float]) -> np.ndarray:
    """(payload, error and sigma 3 s into the hold, at its end) under ff+pid typed 0, at the Modbus rate, the
    readings in the emulator's register counts."""
    m = r.RegisterMap()
    at, end = int(round((HOLD.start_s + 3.0) / DT)), int(round(HOLD.end_s / DT)) - 1
    out = []
    for payload in payloads:
        run = simulate(make_controller("ff+pid"), LONG, payload, plant=default_plant(), dt=DT, model_payload_kg=0.0)
        theta = np.round(run.theta_measured / m.angle_rad_per_count) * m.angle_rad_per_count
        pressure = np.round(run.pressure_measured / m.pressure_pa_per_count) * m.pressure_pa_per_count
        est = PayloadEstimator(nominal_model(), params).run(theta, pressure, DT)
        out.append((payload, est[at, 0] - payload, est[at, 1], est[end, 0] - payload, est[end, 1]))
    return np.array(out)


def test_a_modbus_rig_is_calibrated_on_its_holds_and_meets_2_kg_at_every_payload(holds_file: Path):
    calibrated = rig_estimator_params(capabilities(ModbusSettings(payload_holds_file=holds_file)))
    # paper-sim's muscles: 0.95 of the model's force, a 90-kPa deficit below 0.275 MPa (docs/model.md §2.1)
    assert calibrated.force_scale == pytest.approx(0.95, abs=0.005)
    assert calibrated.low_pressure_deficit_pa == pytest.approx(90e3, abs=15e3)
    g = _errors(calibrated, [float(m) for m in range(0, 46, 5)])
    assert np.all(np.abs(g[:, 1]) <= 2.0) and np.all(np.abs(g[:, 3]) <= 2.0), g
    z = np.concatenate([g[:, 1] / g[:, 2], g[:, 3] / g[:, 4]])
    assert np.mean(np.abs(z) <= 2.0) >= 0.95, z  # the sigma it reports covers the error it makes


def test_without_holds_a_modbus_rig_has_the_uncalibrated_balance_which_misses_2_kg_at_45():
    # before: every Modbus rig, the emulator's included; its sigma says so, but the estimate is off
    uncalibrated = rig_estimator_params(capabilities(ModbusSettings()))
    assert uncalibrated == EstimatorParams()
    g = _errors(uncalibrated, [45.0])
    assert g[0, 3] > 2.0


def test_a_holds_file_that_cannot_calibrate_is_refused(tmp_path: Path):
    good = {"angle_deg": 40.0, "rate_deg_s": 0.0, "pressure_kpa": 300.0, "payload_kg": 15.0}
    cases = {
        "not json": "{",
        "too few": json.dumps({"holds": [good, good]}),
        "a field missing": json.dumps({"holds": [good, good, {"angle_deg": 40.0}]}),
        "nan": json.dumps({"holds": [good, good, {**good, "pressure_kpa": math.nan}]}),
        "angle out of range": json.dumps({"holds": [good, good, {**good, "angle_deg": 200.0}]}),
    }
    for case, text in cases.items():
        path = tmp_path / "holds.json"
        path.write_text(text)
        with pytest.raises(HoldsError):
            load_holds(path)
            pytest.fail(case)
    path.write_text(json.dumps({"holds": [good, good, good]}))
    assert load_holds(path)[0] == pytest.approx((math.radians(40.0), 0.0, 300e3, 15.0))
