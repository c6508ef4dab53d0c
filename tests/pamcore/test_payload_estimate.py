import math

import numpy as np
import pytest

from pamcore.controllers import make_controller
from pamcore.payload_estimate import (
    FeedPolicy,
    PayloadEstimator,
    fed_payload,
    simulate_with_estimate,
    static_payload,
)
from pamcore.plant import default_plant, nominal_model
from pamcore.sim import simulate
from pamcore.statics import hold_pressure
from pamcore.trajectory import lift_hold_return

TRAJ = lift_hold_return()
HOLD = TRAJ.phase("hold")


@pytest.mark.parametrize("theta_deg", [30.0, 60.0, 80.0])
@pytest.mark.parametrize("payload", [0.0, 11.0, 34.0, 45.0])
def test_the_balance_recovers_the_payload_from_the_models_own_static_pressure(theta_deg, payload):
    model = nominal_model()
    theta = math.radians(theta_deg)
    pressure = hold_pressure(model, theta, payload, extending=0.5)
    estimate, band, per_pa = static_payload(theta, pressure, model.pack())
    assert estimate == pytest.approx(payload, abs=1e-9)
    lever = model.arm.gravity * math.sin(theta) * model.arm.link_length_m
    assert band == pytest.approx(model.arm.coulomb_nm / lever, rel=1e-12)
    # d payload / d pressure against the closed form at a second pressure
    up = static_payload(theta, pressure + 1e4, model.pack())[0]
    assert per_pa == pytest.approx((up - estimate) / 1e4, rel=1e-6)


def test_still_arm_at_held_pressure_gives_the_payload_with_confidence():
    model = nominal_model()
    theta = math.radians(70.0)
    pressure = hold_pressure(model, theta, 23.0, extending=0.5)
    est = PayloadEstimator(model).run(np.full(3000, theta), np.full(3000, pressure), 1e-3)
    assert np.isnan(est[400, 0])  # not still for still_time_s yet
    assert est[-1, 0] == pytest.approx(23.0, abs=1e-9)
    assert 0.5 < est[-1, 2] <= 1.0
    friction_sigma = model.arm.coulomb_nm / (9.81 * math.sin(theta) * 0.5) / math.sqrt(3.0)
    assert friction_sigma <= est[-1, 1] < 1.2 * friction_sigma  # the friction band dominates the pressure noise


def test_no_estimate_while_moving_and_confidence_decays():
    theta = np.radians(np.linspace(20.0, 80.0, 5000))  # 12 deg/s
    est = PayloadEstimator().run(theta, np.full(5000, 4e5), 1e-3)
    assert np.all(np.isnan(est[:, 0])) and np.all(est[:, 2] == 0.0)


def test_typed_zero_with_34_kg_on_the_arm_is_found_within_2_kg_3_s_into_the_hold(plant):
    for controller in ("ff+pid", "ff+fuzzy", "pid"):
        r = simulate(make_controller(controller), TRAJ, 34.0, plant=plant, model_payload_kg=0.0)
        est = PayloadEstimator().run(r.theta_measured, r.pressure_measured, 1e-3)
        at = int(round((HOLD.start_s + 3.0) / 1e-3))
        assert abs(est[at, 0] - 34.0) < 2.0, (controller, est[at])
        assert est[at, 2] > 0.5


@pytest.mark.parametrize("controller", ["ff+fuzzy", "ff+pid"])
def test_the_tick_by_tick_run_equals_the_simulator_and_feeding_the_estimate_lowers_the_error(controller):
    plant = default_plant()
    typed = simulate_with_estimate(make_controller(controller), TRAJ, 34.0, 0.0, plant=plant, feed=False)
    reference = simulate(make_controller(controller), TRAJ, 34.0, plant=plant, model_payload_kg=0.0)
    assert np.array_equal(typed.theta, reference.theta)
    fed = simulate_with_estimate(make_controller(controller), TRAJ, 34.0, 0.0, plant=plant, feed=True)

    def rms(r):
        return float(np.degrees(np.sqrt(np.mean((r.theta_desired - r.theta_measured) ** 2))))

    assert rms(fed) < 0.95 * rms(typed)
    assert np.all(np.abs(np.diff(fed.told_kg)) <= FeedPolicy().max_rate_kg_s * 1e-3 + 1e-12)
    assert abs(fed.told_kg[-1] - 34.0) < 3.0  # paper-sim pulls 5 % less than the model: the estimate reads high


def test_feed_policy_latches_and_rate_limits():
    policy = FeedPolicy(min_confidence=0.5, max_rate_kg_s=10.0)
    told, latched = fed_payload(policy, 0.0, 0.0, math.nan, (30.0, 0.3, 0.4), 0.1)
    assert (told, math.isnan(latched)) == (0.0, True)  # not confident yet: the typed payload
    told, latched = fed_payload(policy, 0.0, told, latched, (30.0, 0.3, 0.8), 0.1)
    assert (told, latched) == (1.0, 30.0)
    told, latched = fed_payload(policy, 0.0, told, latched, (math.nan, math.inf, 0.1), 0.1)
    assert (told, latched) == (2.0, 30.0)  # kept through a motion


def test_the_handover_keeps_the_command_continuous():
    from pamcore.controllers.base import Measurement, Reference
    from pamcore.payload_estimate import handover

    a, b = make_controller("ff+pid"), make_controller("ff+pid")
    ref = Reference(math.radians(80.0))
    for c in (a, b):
        for _ in range(500):  # the integral takes up what the model's missing payload leaves
            c.update(0.0, 1e-3, ref, Measurement(math.radians(78.0), 4.5e5, 0.0))
    assert np.array_equal(a.state, b.state) and a.state[0] > 0.03
    measured = Measurement(math.radians(78.0), 4.5e5, 0.0)
    u_old = a.update(0.0, 1e-3, ref, measured).u
    handover(b, ref, measured, 0.0, 34.0)
    u_new = b.update(0.0, 1e-3, ref, Measurement(math.radians(78.0), 4.5e5, 34.0))
    assert u_new.u == pytest.approx(u_old, abs=1e-9)
    assert u_new.feedforward > a.update(0.0, 1e-3, ref, measured).feedforward  # the model now holds the payload
