"""Planned motions (pamcore/planning.py): within their limits by finite differences, minimal in time against
the closed forms, continuous in angle, rate and acceleration."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from pamcore import planning as pl
from pamcore.motion import MotionLimits, check_motion
from pamcore.params import ParameterError
from pamcore.plant import nominal_model

DEG = math.radians(1.0)
V, A, J = 30.0 * DEG, 60.0 * DEG, pl.JERK_LIMIT_DEG_S3 * DEG
DT = 1e-4


def _sampled(from_rad: float, to_rad: float, limits: pl.MoveLimits) -> tuple[np.ndarray, np.ndarray]:
    segments = pl.move_segments(from_rad, to_rad, 0.0, limits)
    end = segments[-1].end_s
    t = np.arange(0.0, end + 0.2, DT)
    pos = np.full_like(t, from_rad)
    for seg in segments:
        inside = (t >= seg.start_s) & (t < seg.end_s)
        pos[inside] = seg.cubic_at(t[inside] - seg.start_s)[0]
    pos[t >= end] = to_rad
    return t, pos


@pytest.mark.parametrize("distance_deg", [0.7, 5.0, 20.0, 29.0, 31.0, 70.0, -90.0])
def test_the_limits_hold_by_finite_differences(distance_deg: float) -> None:
    limits = pl.MoveLimits(V, A, J)
    _, pos = _sampled(0.2, 0.2 + distance_deg * DEG, limits)
    vel = np.diff(pos) / DT
    acc = np.diff(vel) / DT
    jerk = np.diff(acc) / DT
    assert np.max(np.abs(vel)) <= V * (1 + 1e-6)
    assert np.max(np.abs(acc)) <= A * (1 + 1e-3)  # a difference of differences: O(J dt) of rounding
    assert np.max(np.abs(jerk)) <= J * 1.01
    assert pos[-1] == pytest.approx(0.2 + distance_deg * DEG, abs=1e-12)


@pytest.mark.parametrize("distance_deg", [2.0, 10.0, 15.0, 40.0, 100.0])
def test_without_a_jerk_limit_the_move_is_the_closed_form_minimum_of_rate_and_acceleration(distance_deg: float) -> None:
    d = distance_deg * DEG
    expected = d / V + V / A if d >= V * V / A else 2.0 * math.sqrt(d / A)
    assert pl.minimal_time(d, pl.MoveLimits(V, A, math.inf)) == pytest.approx(expected, rel=1e-12)
    segments = pl.move_segments(0.0, d, 0.0, pl.MoveLimits(V, A, math.inf))
    assert segments[-1].end_s == pytest.approx(expected, rel=1e-12)


def test_with_the_jerk_limit_each_regime_is_its_closed_form_minimum() -> None:
    limits = pl.MoveLimits(V, A, J)
    # rate reached (a long move): D/v + v/a + a/j
    d = 70.0 * DEG
    assert pl.minimal_time(d, limits) == pytest.approx(d / V + V / A + A / J, rel=1e-12)
    assert pl.profile(d, limits).peak_rate == pytest.approx(V)
    # only the jerk binds (a short move): 4 (D / 2j)^(1/3)
    d = 1.0 * DEG
    assert pl.minimal_time(d, limits) == pytest.approx(4.0 * (d / (2.0 * J)) ** (1.0 / 3.0), rel=1e-12)
    assert pl.profile(d, limits).peak_accel < A and pl.profile(d, limits).peak_rate < V
    # acceleration reached, rate not: the peak rate solves D = v (v/a + a/j)
    slow = pl.MoveLimits(V, A, 10 * J)
    d = 12.0 * DEG
    prof = pl.profile(d, slow)
    v = prof.peak_rate
    assert v < V and prof.peak_accel == pytest.approx(A)
    assert v * (v / A + A / (10 * J)) == pytest.approx(d, rel=1e-12)
    assert prof.duration_s == pytest.approx(d / v + v / A + A / (10 * J), rel=1e-12)


def test_a_plan_is_continuous_and_passes_the_rigs_motion_check() -> None:
    plan = pl.plan_lift_hold_return(
        nominal_model(), rest_rad=10 * DEG, hold_rad=80 * DEG, payload_kg=34.0, rate_rad_s=V, accel_rad_s2=A
    )
    segments = plan.trajectory.segments
    for before, after in itertools.pairwise(segments):
        end_pos, end_vel, end_acc = (float(x[0]) for x in before.cubic_at(np.array([before.end_s - before.start_s])))
        if after.start_s == pytest.approx(before.end_s):
            assert after.from_rad == pytest.approx(end_pos, abs=1e-9)
            assert after.rate_rad_s == pytest.approx(end_vel, abs=1e-9)
            assert after.accel_rad_s2 == pytest.approx(end_acc, abs=1e-9)
        else:  # the hold between the moves: at rest there
            assert end_vel == pytest.approx(0.0, abs=1e-9) and after.rate_rad_s == 0.0
    check_motion(plan.trajectory, MotionLimits())
    t = np.arange(0.0, plan.trajectory.duration_s, 1e-3)
    pos, _vel, _ = plan.trajectory.sample(t)
    assert np.max(np.abs(np.diff(pos))) / 1e-3 <= V * (1 + 1e-6)
    assert [p.name for p in plan.trajectory.phases] == ["rest", "lift", "hold", "return", "final_rest"]
    assert pos[0] == pytest.approx(10 * DEG) and pos[-1] == pytest.approx(10 * DEG)
    assert np.max(pos) == pytest.approx(80 * DEG)


def test_the_valve_binds_the_return_of_a_heavy_payload() -> None:
    model = nominal_model()
    plan = pl.plan_lift_hold_return(
        model, rest_rad=10 * DEG, hold_rad=80 * DEG, payload_kg=45.0, rate_rad_s=V, accel_rad_s2=A
    )
    assert plan.binding_return == "valve" and plan.return_rate_rad_s < V
    assert plan.return_rate_rad_s == pytest.approx(plan.valve_return_rad_s)
    down = pl.MoveLimits(plan.valve_return_rad_s, A, J)
    assert plan.return_s == pytest.approx(pl.minimal_time(70 * DEG, down), rel=1e-9)
    # an empty arm's lift is the rate limit's: the open valve would fill far faster
    light = pl.plan_lift_hold_return(
        model, rest_rad=10 * DEG, hold_rad=80 * DEG, payload_kg=0.0, rate_rad_s=V, accel_rad_s2=A
    )
    assert light.binding_lift == "rate" and light.valve_lift_rad_s > 3 * V


@pytest.mark.parametrize("payload_kg", [0.0, 23.0, 45.0])
def test_a_return_onto_the_stop_is_a_motion_not_a_creep(payload_kg: float) -> None:
    # at 0 deg the muscles hold next to nothing and next to nothing vents: the valve's rate there tends to
    # 0, and a plan down to the stop once lasted 19e6 s (the fuzzer's 254-GiB preview)
    model = nominal_model()
    plan = pl.plan_lift_hold_return(
        model, rest_rad=0.0, hold_rad=80 * DEG, payload_kg=payload_kg, rate_rad_s=V, accel_rad_s2=A
    )
    assert 2.5 < plan.return_s < 10.0  # 80 deg at 8-30 deg/s
    # the valve still binds a heavy return; the stop's last fraction of a degree does not set it
    assert plan.return_rate_rad_s >= 8 * DEG
    just_above = pl.valve_rate_limit(model, 80 * DEG, 2 * DEG, payload_kg)
    assert pl.valve_rate_limit(model, 80 * DEG, 0.0, payload_kg) == pytest.approx(just_above, rel=0.5)


def test_the_valve_rate_is_what_the_plant_fills_at() -> None:
    """At the valve's rate the fully open valve keeps the pressure on the holding curve: the plant's own
    pressure equation (eq 3) at that rate and full fill gives dp/dt = dp_hold/dtheta * omega."""
    from pamcore import layout as ix
    from pamcore.arm import joint_geometry
    from pamcore.muscle import muscle_state
    from pamcore.statics import hold_pressure
    from pamcore.valve import COMMAND_LIMIT_V, valve_flows

    model = nominal_model()
    p = model.pack()
    theta, payload = 60 * DEG, 23.0
    omega = pl.valve_rate_limit(model, theta, theta + 1e-9, payload)  # one angle: the limit there
    p_abs = hold_pressure(model, theta, payload) + p[ix.P_ATM]
    dl, arm = joint_geometry(theta, p)
    volume, dv_dl = muscle_state(dl, p)[3:5]
    inflow, _ = valve_flows(COMMAND_LIMIT_V, p_abs, p)
    rt = p[ix.GAS_R] * p[ix.TEMPERATURE]
    dp_dt = rt / volume * p[ix.ALPHA_IN] * inflow - p[ix.ALPHA_VOLUME] * p_abs * (-dv_dl * arm * omega) / volume
    slope = (hold_pressure(model, theta + 1e-5, payload) - hold_pressure(model, theta - 1e-5, payload)) / 2e-5
    assert dp_dt == pytest.approx(slope * omega, rel=1e-4)


def test_bad_plans_are_refused() -> None:
    model = nominal_model()
    with pytest.raises(ParameterError, match="hold_angle_deg"):
        pl.plan_lift_hold_return(model, rest_rad=0.3, hold_rad=0.3, payload_kg=0.0, rate_rad_s=V, accel_rad_s2=A)
    with pytest.raises(ParameterError):
        pl.MoveLimits(math.nan, A, J)
    with pytest.raises(ParameterError):
        pl.MoveLimits(V, 0.0, J)
