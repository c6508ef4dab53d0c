"""The loop's adaptation object over a simulated run: the estimate is fed, events are few, gains follow."""

import math

import numpy as np

from app.control.drivers import Capabilities
from app.control.proc.adaptive import Adaptive, calibrated_for, rig_estimator_params
from pamcore.controllers import make_controller
from pamcore.controllers.gains import FeedforwardFuzzyGains
from pamcore.gain_schedule import GainSchedule
from pamcore.plant import default_plant, nominal_model
from pamcore.sim import simulate
from pamcore.trajectory import lift_hold_return


def test_adaptation_over_a_run_with_the_wrong_typed_payload():
    traj = lift_hold_return()
    r = simulate(make_controller("ff+fuzzy"), traj, 34.0, plant=default_plant(), model_payload_kg=0.0)
    schedule = GainSchedule(
        payloads_kg=(11.0, 45.0),
        gains=(FeedforwardFuzzyGains(h=0.5), FeedforwardFuzzyGains(h=0.9)),
    )
    # calibrated as the control process calibrates a simulated rig (app.control.proc.adaptive.rig_estimator_params)
    a = Adaptive.for_run(nominal_model(), 0.0, feed=True, schedule=schedule, params=calibrated_for(default_plant()))
    assert a.initial_gains(0.0) == schedule.gains[0]
    events, told, last_gains = [], [], None
    for theta, pressure in zip(r.theta_measured, r.pressure_measured, strict=True):
        out = a.tick(float(theta), float(pressure), 1e-3, 0.0)
        events += out.events
        told.append(out.model_payload_kg)
        last_gains = out.gains or last_gains
    kinds = [k for k, _ in events]
    assert kinds[0] == "payload_estimate_used" and kinds.count("schedule_move") >= 1
    assert len(events) < 20  # a handful of records, not one per tick
    assert abs(told[-1] - 34.0) < 0.5 and told[0] == 0.0
    # the gains went the schedule's way for the payload it was told
    assert last_gains is not None
    assert math.isclose(last_gains.h, schedule.at(told[-1]).h, rel_tol=0.02)
    assert np.all(np.abs(np.diff(told)) <= 20.0 * 1e-3 + 1e-12)


def test_without_feed_the_typed_payload_is_kept_and_the_estimate_still_runs():
    a = Adaptive.for_run(nominal_model(), 23.0)
    out = None
    for _ in range(2000):
        out = a.tick(math.radians(60.0), 4e5, 1e-3, 23.0)
    assert out is not None and out.model_payload_kg == 23.0 and math.isfinite(out.estimate_kg) and out.gains is None


def test_a_simulated_rig_is_calibrated_and_any_other_rig_is_not():
    from app.control.drivers.sim import SimulatorDriver
    from pamcore.payload_estimate import EstimatorParams
    from pamcore.plant import rig_like_plant

    for plant, deficit_pa in ((default_plant(), 90e3), (rig_like_plant(), 150e3)):
        driver = SimulatorDriver(dt=1e-3, rest_angle_rad=math.radians(10.0), params=plant)
        params = rig_estimator_params(driver.capabilities)
        assert abs(params.force_scale - 0.95) < 0.003 and abs(params.low_pressure_deficit_pa - deficit_pa) <= 10e3
        assert params.force_sigma == 0.0
    # a rig whose capabilities name no plant it runs: uncalibrated
    real = Capabilities(max_rate_hz=500.0, default_rate_hz=500.0, sample_counter=True)
    assert rig_estimator_params(real) == EstimatorParams()
