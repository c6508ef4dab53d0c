import math

import numpy as np
import pytest

from pamcore.metrics import combined_score, lag, score, total_curvature, tracking_error_integral
from pamcore.trajectory import lift_hold_return

DT = 1e-3
T = np.arange(0, 10, DT)


def test_nu_of_a_constant_and_a_sinusoidal_error():
    ref = np.zeros_like(T)
    assert tracking_error_integral(T, ref, np.full_like(T, 0.1)) == pytest.approx(0.01 * T[-1], rel=1e-9)
    wave = 0.05 * np.sin(2 * np.pi * 0.5 * T)
    assert tracking_error_integral(T, ref, wave) == pytest.approx(0.05**2 * T[-1] / 2, rel=2e-3)


def test_curvature_closed_forms():
    assert total_curvature(T, 0.3 * T) == pytest.approx(0.0, abs=1e-9)
    c = 0.4
    # theta = c t^2 / 2: kappa = c / (1 + c^2 t^2)^(3/2), integral = c t / sqrt(1 + c^2 t^2)
    tf = T[-1]
    assert total_curvature(T, 0.5 * c * T**2) == pytest.approx(c * tf / math.sqrt(1 + (c * tf) ** 2), rel=1e-4)
    # the signed integral would vanish for a rest-to-rest move; |kappa| does not
    move = np.where(T < 5, 0.5 * c * T**2, 0.5 * c * 25 + 5 * c * (T - 5) - 0.5 * c * (T - 5) ** 2)
    assert total_curvature(T, move) > 0.5


def test_lag_recovers_a_known_delay():
    ref = np.clip((T - 2.0) * 0.2, 0, 1.0)
    delayed = np.clip((T - 2.8) * 0.2, 0, 1.0)
    assert lag(T, ref, delayed, 2.0, 7.0) == pytest.approx(0.8, abs=1.5e-3)


def test_combined_score_is_one_for_the_best_of_both():
    nu = np.array([1.0, 2.0, 4.0])
    omega = np.array([3.0, 6.0, 3.5])
    j = combined_score(nu, omega)
    assert j[0] == pytest.approx(1.0)
    assert j[1] == pytest.approx(0.25 * 2 + 0.75 * 2)
    with pytest.raises(ValueError):
        combined_score(np.array([1.0, 0.0]), omega[:2])


def test_per_phase_scores_on_a_synthetic_run():
    traj = lift_hold_return()
    t = np.arange(0, traj.duration_s, DT)
    ref, _, _ = traj.sample(t)
    actual, _, _ = traj.sample(t - 0.5)  # half a second late everywhere
    actual = actual + np.where(t > 20.5, -math.radians(1.0), 0.0)  # ends 1 deg low
    m = score(t, ref, actual, traj.phases)
    assert m.overall.lag_s == pytest.approx(0.5, abs=1.5e-3)
    assert m.phases["lift"].max_error_deg == pytest.approx(7.0, abs=0.02)
    assert m.phases["final_rest"].steady_state_error_deg == pytest.approx(1.0, abs=1e-9)
    assert m.overall.undershoot_deg == pytest.approx(1.0, abs=1e-9)
    assert m.phases["hold"].settling_time_s == pytest.approx(0.5 - 2.0 / 14.0, abs=2e-3)
    assert m.overall.rms_error_deg > 0


def test_lag_of_an_arm_ahead_of_its_reference_is_negative():
    ref = np.clip((T - 2.0) * 0.2, 0, 1.0)
    early = np.clip((T - 1.4) * 0.2, 0, 1.0)
    assert lag(T, ref, early, 2.0, 7.0) == pytest.approx(-0.6, abs=1.5e-3)


def test_start_delay_is_the_time_to_rise_one_degree():
    from pamcore.metrics import start_delay

    # at rest at 10 deg until 5.7 s, then rising at 2 deg/s: 1 deg above the value at 5 s after 0.7 + 0.5 s
    theta = np.radians(10.0 + np.clip(T - 5.7, 0, None) * 2.0)
    assert start_delay(T, theta, 5.0) == pytest.approx(1.2, abs=1.5e-3)
    assert np.isnan(start_delay(T, np.full_like(T, 0.2), 5.0))


def test_score_reports_the_start_delay_of_the_lift():
    traj = lift_hold_return()
    t = np.arange(0, traj.duration_s, DT)
    ref, _, _ = traj.sample(t)
    actual, _, _ = traj.sample(t - 0.5)
    # the ramp rises 14 deg/s, so 1 deg takes 1/14 s after the half second of delay
    assert score(t, ref, actual, traj.phases).start_delay_s == pytest.approx(0.5 + 1 / 14, abs=1.5e-3)


def test_batch_scores_smooth_a_noisy_measured_angle_like_single_scores():
    from pamcore.metrics import CURVATURE_CUTOFF_HZ, score_batch

    rng = np.random.default_rng(3)
    traj = lift_hold_return()
    t = np.arange(0, traj.duration_s, DT)
    ref, _, _ = traj.sample(t)
    measured = np.round((ref + rng.normal(0, math.radians(0.1), t.size)) / math.radians(0.15)) * math.radians(0.15)
    single = score(t, ref, measured, curvature_cutoff_hz=CURVATURE_CUTOFF_HZ).overall.omega
    batch = score_batch(t, ref, measured[None, :], curvature_cutoff_hz=CURVATURE_CUTOFF_HZ).omega[0]
    assert batch == pytest.approx(single, rel=1e-9)
    assert score(t, ref, measured).overall.omega > 20 * single  # raw sensor steps make the curvature noise
