import math

import numpy as np
import pytest

from pamcore.controllers import make_controller
from pamcore.payload_estimate import (
    EstimatorParams,
    FeedPolicy,
    PayloadEstimator,
    calibrate,
    calibration_holds,
    fed_payload,
    simulate_with_estimate,
    static_payload,
)
from pamcore.plant import default_plant, nominal_model, rig_like_plant
from pamcore.sim import simulate
from pamcore.statics import hold_pressure
from pamcore.trajectory import PayloadChange, PayloadSchedule, lift_hold_return

TRAJ = lift_hold_return()
HOLD = TRAJ.phase("hold")
LONG = lift_hold_return(hold_s=10.0)  # the 10-s hold
LONG_HOLD = LONG.phase("hold")
EXACT = EstimatorParams(force_sigma=0.0, deficit_sigma_pa=0.0)  # the model is the rig


@pytest.fixture(scope="module")
def calibrated():
    holds = calibration_holds(default_plant(), [0.0, 15.0, 30.0, 45.0], [40.0, 80.0])
    return calibrate(nominal_model(), holds)


def _grid(params, controller, payloads, typed_zero, plant=None):
    """(payload, error and sigma 3 s into the hold, error and sigma at its end, confidence at 3 s) per payload."""
    out = []
    at, end = int(round((LONG_HOLD.start_s + 3.0) / 1e-3)), int(round(LONG_HOLD.end_s / 1e-3)) - 1
    for m in payloads:
        typed = 0.0 if typed_zero else m
        r = simulate(make_controller(controller), LONG, m, plant=plant or default_plant(), model_payload_kg=typed)
        est = PayloadEstimator(nominal_model(), params).run(r.theta_measured, r.pressure_measured, 1e-3)
        out.append((m, est[at, 0] - m, est[at, 1], est[end, 0] - m, est[end, 1], est[at, 2]))
    return np.array(out)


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
    est = PayloadEstimator(model, EXACT).run(np.full(3000, theta), np.full(3000, pressure), 1e-3)
    assert np.isnan(est[400, 0])  # not still for still_time_s yet
    assert est[-1, 0] == pytest.approx(23.0, abs=1e-9)
    assert 0.5 < est[-1, 2] <= 1.0
    friction_sigma = model.arm.coulomb_nm / (9.81 * math.sin(theta) * 0.5) / math.sqrt(3.0)
    assert friction_sigma <= est[-1, 1] < 1.2 * friction_sigma  # the friction band dominates the pressure noise


def test_no_estimate_while_moving_and_confidence_decays():
    theta = np.radians(np.linspace(20.0, 80.0, 5000))  # 12 deg/s
    est = PayloadEstimator().run(theta, np.full(5000, 4e5), 1e-3)
    assert np.all(np.isnan(est[:, 0])) and np.all(est[:, 2] == 0.0)


def test_calibration_on_holds_at_known_payloads_finds_the_rigs_muscle_force(calibrated):
    # paper-sim's muscles pull 0.95 of the model's with a 90-kPa deficit; rig-like's deficit is 150 kPa
    assert calibrated.force_scale == pytest.approx(0.95, abs=0.003)
    assert calibrated.low_pressure_deficit_pa == pytest.approx(90e3, abs=10e3)
    assert calibrated.model_sigma_kg < 0.1 and calibrated.force_sigma == calibrated.deficit_sigma_pa == 0.0
    rig = calibrate(nominal_model(), calibration_holds(rig_like_plant(), [0.0, 15.0, 30.0, 45.0], [40.0, 80.0]))
    assert rig.force_scale == pytest.approx(0.95, abs=0.003)
    assert rig.low_pressure_deficit_pa == pytest.approx(150e3, abs=10e3)


@pytest.mark.parametrize("typed_zero", [False, True], ids=["typed", "typed-0"])
def test_within_2_kg_at_every_payload_3_s_into_the_hold_and_sigma_covers_the_error(calibrated, typed_zero):
    """The issue: typed 45 read 47.53 kg (sigma 0.24) after a 10-s hold; typed 0 with 45 kg on it was 2.7-3.1
    kg off 3 s into the hold. Every kilogram 0-45 under ff+pid, typed right and typed 0."""
    g = _grid(calibrated, "ff+pid", [float(m) for m in range(46)], typed_zero)
    assert np.all(np.abs(g[:, 1]) <= 2.0) and np.all(np.abs(g[:, 3]) <= 2.0), g[np.argmax(np.abs(g[:, 1]))]
    z = np.concatenate([g[:, 1] / g[:, 2], g[:, 3] / g[:, 4]])
    assert np.mean(np.abs(z) <= 2.0) >= 0.95, np.sort(np.abs(z))[-5:]
    assert abs(g[45, 3]) < 0.5  # the 45 kg after the hold (was +2.53)


@pytest.mark.parametrize("controller", ["ff+fuzzy", "pid", "fuzzy"])
def test_within_2_kg_under_every_controller_typed_zero(calibrated, controller):
    g = _grid(calibrated, controller, [0.0, 5.0, 15.0, 27.0, 34.0, 40.0, 45.0], typed_zero=True)
    assert np.all(np.abs(g[:, 1]) <= 2.0) and np.all(np.abs(g[:, 3]) <= 2.0), g
    z = np.concatenate([g[:, 1] / g[:, 2], g[:, 3] / g[:, 4]])
    assert np.mean(np.abs(z) <= 2.0) >= 0.95, z


def test_uncalibrated_the_estimate_says_how_unsure_it_is():
    """Without a calibration the balance is the model's, and the rig's muscles are not (docs/model.md §2.1):
    the bias stays, but sigma covers it and the confidence says not to feed it."""
    g = _grid(EstimatorParams(), "ff+pid", [0.0, 11.0, 23.0, 34.0, 45.0], typed_zero=False)
    z = np.concatenate([g[:, 1] / g[:, 2], g[:, 3] / g[:, 4]])
    assert np.all(np.abs(z) <= 2.0), z
    assert g[-1, 3] > 2.0 and g[-1, 4] > 1.2  # 45 kg still reads high, and says so (sigma was 0.24)
    assert g[-1, 5] < FeedPolicy().min_confidence  # and is not sure enough to be fed (confidence was 0.95)


def test_a_27_kg_person_getting_in_during_the_hold_is_found_within_2_kg_3_s_later(calibrated):
    change = LONG_HOLD.start_s + 1.0
    schedule = PayloadSchedule(0.0, (PayloadChange(change, 27.0, 0.5),))
    r = simulate(make_controller("ff+fuzzy"), LONG, schedule, plant=default_plant(), model_payload_kg=0.0)
    est = PayloadEstimator(nominal_model(), calibrated).run(r.theta_measured, r.pressure_measured, 1e-3)
    at = int(round((change + 0.5 + 3.0) / 1e-3))
    assert abs(est[at, 0] - 27.0) <= 2.0 and abs(est[at, 0] - 27.0) <= 2.0 * est[at, 1], est[at]


@pytest.mark.parametrize("controller", ["ff+fuzzy", "ff+pid"])
def test_the_tick_by_tick_run_equals_the_simulator_and_feeding_the_estimate_lowers_the_error(controller, calibrated):
    plant = default_plant()
    typed = simulate_with_estimate(make_controller(controller), TRAJ, 34.0, 0.0, plant=plant, feed=False)
    reference = simulate(make_controller(controller), TRAJ, 34.0, plant=plant, model_payload_kg=0.0)
    assert np.array_equal(typed.theta, reference.theta)
    fed = simulate_with_estimate(
        make_controller(controller), TRAJ, 34.0, 0.0, plant=plant, feed=True, params=calibrated
    )

    def rms(r):
        return float(np.degrees(np.sqrt(np.mean((r.theta_desired - r.theta_measured) ** 2))))

    assert rms(fed) < 0.95 * rms(typed)
    assert np.all(np.abs(np.diff(fed.told_kg)) <= FeedPolicy().max_rate_kg_s * 1e-3 + 1e-12)
    assert abs(fed.told_kg[-1] - 34.0) < 0.5  # calibrated: no longer 1.5 kg high on paper-sim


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
