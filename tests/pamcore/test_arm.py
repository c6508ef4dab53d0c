import math

import numpy as np
import pytest

from pamcore.arm import (
    ROTATION_LIMIT_RAD,
    crank_direction,
    crank_direction_near,
    gravity_torque,
    joint_geometry,
    required_torque,
    stop_torque,
    tanh_by_exp,
    tendon_angle,
    tendon_length,
)

# docs/model.md §4 geometry table: angle, dL/L0, r_perp [m], theta_f [deg]
TABLE = [
    (0, 0.000, 0.0200, 13.6),
    (20, 0.022, 0.0300, 6.9),
    (45, 0.061, 0.0407, 0.5),
    (60, 0.089, 0.0456, 4.1),
    (90, 0.153, 0.0499, 7.4),
    (100, 0.174, 0.0486, 6.3),
]


@pytest.mark.parametrize("angle, ratio, moment_arm, theta_f", TABLE)
def test_joint_geometry_table(model, angle, ratio, moment_arm, theta_f):
    p = model.pack()
    dl, r = joint_geometry(math.radians(angle), p)
    assert dl / 0.40 == pytest.approx(ratio, abs=6e-4)
    assert r == pytest.approx(moment_arm, abs=6e-5)
    assert math.degrees(tendon_angle(math.radians(angle), p)) == pytest.approx(theta_f, abs=0.06)


def test_moment_arm_is_minus_the_derivative_of_tendon_length(model):
    p = model.pack()
    for theta in np.radians(np.linspace(0, 110, 23)):
        h = 1e-6
        numeric = -(tendon_length(theta + h, p) - tendon_length(theta - h, p)) / (2 * h)
        assert joint_geometry(theta, p)[1] == pytest.approx(numeric, rel=1e-7)


def test_contraction_is_monotonic_and_reaches_17_4_percent(model):
    p = model.pack()
    contraction = [joint_geometry(a, p)[0] for a in np.radians(np.linspace(0, 100, 201))]
    assert np.all(np.diff(contraction) > 0)
    assert contraction[-1] / 0.40 == pytest.approx(0.174, abs=0.005)


def test_gravity_torque_closed_form(model):
    p = model.pack()
    # (7 kg * 0.25 m + 45 kg * 0.5 m) * 9.81 * sin(90 deg)
    assert gravity_torque(math.pi / 2, 45.0, p) == pytest.approx(237.8925)
    assert required_torque(math.pi / 2, 0.0, 0.0, 45.0, p) == pytest.approx(237.8925)


def test_required_torque_adds_inertia_and_friction(model):
    p = model.pack()
    base = required_torque(1.0, 0.0, 0.0, 23.0, p)
    inertia = model.arm.link_inertia_kgm2 + 23.0 * 0.5**2
    assert required_torque(1.0, 0.0, 2.0, 23.0, p) - base == pytest.approx(2.0 * inertia)
    # 20 N m s/rad * 1 rad/s + 2 N m * tanh(100)
    assert required_torque(1.0, 1.0, 0.0, 23.0, p) - base == pytest.approx(22.0, rel=1e-9)


def test_stops_push_back_only_when_penetrated(model):
    p = model.pack()
    assert stop_torque(math.radians(50), 0.0, p) == 0.0
    assert stop_torque(math.radians(-1), 0.0, p) > 0
    assert stop_torque(math.radians(111), 0.0, p) < 0
    # leaving the stop fast: the damper does not pull the arm into it
    assert stop_torque(math.radians(-0.01), 10.0, p) == 0.0


def test_rotated_crank_direction_matches_libm_to_round_off(model):
    p = model.pack()
    worst = 0.0
    for theta0 in np.radians([0.0, 17.0, 45.0, 89.0, 110.0]):
        s0, c0 = crank_direction(theta0, p)
        for offset in np.linspace(-ROTATION_LIMIT_RAD, ROTATION_LIMIT_RAD, 81)[1:-1]:
            s, c = crank_direction_near(theta0 + offset, theta0, s0, c0, p)
            exact = crank_direction(theta0 + offset, p)
            worst = max(worst, abs(s - exact[0]), abs(c - exact[1]))
            assert s * s + c * c == pytest.approx(1.0, abs=1e-15)
    assert worst < 1e-15
    # beyond the limit it is libm's own
    far = math.radians(30.0)
    assert crank_direction_near(far + 0.5, far, *crank_direction(far, p), p) == crank_direction(far + 0.5, p)


def test_tanh_by_exp_is_tanh_to_round_off_and_saturates():
    xs = np.concatenate([np.linspace(-25.0, 25.0, 2001), [-1e-12, 1e-12, -400.0, 400.0, -1e308, 1e308]])
    assert max(abs(tanh_by_exp(x) - math.tanh(x)) for x in xs) < 4e-16
    assert tanh_by_exp(math.inf) == 1.0 and tanh_by_exp(-math.inf) == -1.0
    assert math.isnan(tanh_by_exp(math.nan))
