"""Still holds found in recorded runs (pamcore/still_holds.py): against closed forms on synthetic signals,
and as calibration holds: paper-sim's runs give back its muscles' known force scale and deficit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pamcore.controllers import make_controller
from pamcore.params import ParameterError
from pamcore.payload_estimate import calibrate
from pamcore.plant import default_plant, nominal_model
from pamcore.sim import simulate
from pamcore.still_holds import StillnessParams, still_holds
from pamcore.trajectory import lift_hold_return

DT = 1e-3


def _signal(seconds: float, seed: int = 0) -> tuple[np.ndarray, np.random.Generator]:
    return np.arange(int(round(seconds / DT))) * DT, np.random.default_rng(seed)


def test_a_still_stretch_gives_its_means_and_a_moving_one_none():
    t, rng = _signal(10.0)
    # still at 0.7 rad for 6 s (noise 0.1 deg RMS), then a 5 deg/s ramp
    theta = np.where(t < 6.0, 0.7, 0.7 + math.radians(5.0) * (t - 6.0)) + rng.normal(0.0, math.radians(0.1), t.size)
    pressure = np.where(t < 6.0, 300e3, 250e3) + rng.normal(0.0, 1e3, t.size)
    payload = np.full(t.size, 20.0)
    holds = still_holds(t, theta, pressure, payload)
    assert len(holds) == 1
    angle, rate, mean_pressure, mass = holds[0]
    # the last 2 s before the ramp, less the 0.5 s of the stillness windows that may see its onset
    assert angle == pytest.approx(0.7, abs=math.radians(0.02))
    assert abs(rate) < math.radians(0.05)
    assert mean_pressure == pytest.approx(300e3, abs=200.0)
    assert mass == 20.0


def test_a_hold_needs_settling_time_one_payload_and_a_slow_enough_drift():
    t, rng = _signal(10.0, seed=1)
    noise = rng.normal(0.0, math.radians(0.1), t.size)
    pressure = np.full(t.size, 300e3)
    still = 0.7 + noise
    # 3.5 s of stillness (under settle 2 s + average 2 s + the 0.5-s trim): none
    short = np.where(t < 3.5, still, 0.7 + 0.1 * (t - 3.5))
    assert still_holds(t, short, pressure, np.zeros(t.size)) == []
    # a payload change halfway: two stretches of 5 s, each a hold with its own payload
    stepped = np.where(t < 5.0, 10.0, 30.0)
    holds = still_holds(t, still, pressure, stepped)
    assert [h[3] for h in holds] == [10.0, 30.0]
    # a creep of 2 deg/s is motion; 0.5 deg/s is still (under the default 1 deg/s)
    assert still_holds(t, still + math.radians(2.0) * t, pressure, np.zeros(t.size)) == []
    creeping = still_holds(t, still + math.radians(0.5) * t, pressure, np.zeros(t.size))
    assert len(creeping) == 1 and creeping[0][1] == pytest.approx(math.radians(0.5), rel=0.05)


def test_stillness_parameters_are_bounded():
    with pytest.raises(ParameterError, match="average_s"):
        StillnessParams(average_s=0.0)
    with pytest.raises(ParameterError, match="max_rate_rad_s"):
        StillnessParams(max_rate_rad_s=math.nan)


def test_paper_sims_runs_give_back_its_muscles_force_scale_and_deficit():
    # paper-sim's muscles pull 0.95 of the model's force with a 90-kPa deficit at low pressure
    # (docs/model.md §2.1); pamcore.payload_estimate.calibration_holds finds the same from set holds
    plant = default_plant()
    holds = []
    for angle in (40.0, 80.0):
        trajectory = lift_hold_return(hold_deg=angle, hold_s=8.0, return_s=1.0, final_rest_s=0.5)
        for payload in (0.0, 15.0, 30.0, 45.0):
            run = simulate(make_controller("ff+pid"), trajectory, payload, plant=plant, dt=DT, seed=0)
            found = still_holds(run.t, run.theta_measured, run.pressure_measured, np.full(run.t.size, payload))
            hold = [h for h in found if h[0] > math.radians(20.0)]
            assert len(hold) == 1, found  # the hold phase (and, at 45 kg, the sagging rest before the lift)
            # ff+pid holds 1.7 deg short at 80 deg, 0 kg
            assert hold[0][0] == pytest.approx(math.radians(angle), abs=math.radians(2.5))
            holds.extend(hold)
    fitted = calibrate(nominal_model(), holds)
    assert fitted.force_scale == pytest.approx(0.95, abs=0.003)
    assert fitted.low_pressure_deficit_pa == pytest.approx(90e3, abs=5e3)
    assert fitted.model_sigma_kg < 0.1
