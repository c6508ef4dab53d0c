import math

import numpy as np
import pytest

from pamcore.params import ParameterError
from pamcore.trajectory import PayloadChange, PayloadSchedule, lift_hold_return, steps, waypoints

DT = 1e-3


def test_default_lift_hold_return():
    traj = lift_hold_return()
    assert traj.duration_s == 25.0
    assert [p.name for p in traj.phases] == ["rest", "lift", "hold", "return", "final_rest"]
    pos, vel, acc = traj.sample(np.array([0.0, 7.5, 12.5, 17.5, 24.9]))
    assert np.degrees(pos) == pytest.approx([10, 45, 80, 45, 10])
    assert np.degrees(vel) == pytest.approx([0, 14, 0, -14, 0])
    assert np.all(acc == 0)


def test_smooth_ramps_have_consistent_analytic_derivatives_and_are_continuous():
    traj = lift_hold_return(shape="smooth")
    t = np.arange(0, traj.duration_s, DT)
    pos, vel, acc = traj.sample(t)
    assert np.max(np.abs(np.gradient(pos, DT) - vel)) < 1e-4
    assert np.max(np.abs(np.gradient(vel, DT) - acc)) < 2e-3
    # continuity: no jumps in position or rate anywhere, the peak rate is 1.875 x the linear one
    assert np.max(np.abs(np.diff(pos))) < math.radians(0.05)
    assert np.max(np.abs(np.diff(vel))) < 1e-3
    assert math.degrees(traj.peak_rate()) == pytest.approx(1.875 * 14.0)


def test_steps_and_waypoints():
    traj = steps(initial_deg=10, steps_deg=[(2.0, 30.0), (5.0, 20.0)], duration_s=8.0)
    pos, vel, _ = traj.sample(np.array([0.0, 1.999, 2.0, 4.0, 6.0]))
    assert np.degrees(pos) == pytest.approx([10, 10, 30, 30, 20])
    assert np.all(vel == 0)
    wp = waypoints(points=[(0.0, 10.0), (4.0, 50.0), (6.0, 40.0)], shape="linear", hold_after_s=2.0)
    assert wp.duration_s == 8.0
    pos, _, _ = wp.sample(np.array([2.0, 5.0, 7.0]))
    assert np.degrees(pos) == pytest.approx([30, 45, 40])


@pytest.mark.parametrize(
    "make",
    [
        lambda: lift_hold_return(lift_s=math.nan),
        lambda: lift_hold_return(hold_s=-1.0),
        lambda: steps(initial_deg=10, steps_deg=[(3.0, 20.0), (2.0, 30.0)], duration_s=5.0),
        lambda: waypoints(points=[(0.0, 10.0), (0.0, 20.0)]),
        lambda: waypoints(points=[(1.0, 10.0), (2.0, 20.0)]),
    ],
)
def test_bad_trajectories_are_refused(make):
    with pytest.raises(ParameterError):
        make()


def test_payload_ramps_and_steps():
    schedule = PayloadSchedule(0.0, (PayloadChange(10.0, 27.0, 2.0), PayloadChange(20.0, 0.0, 0.0)))
    mass = schedule.sample(np.array([9.9, 10.0, 11.0, 12.0, 19.99, 20.0]))
    assert mass == pytest.approx([0.0, 0.0, 13.5, 27.0, 27.0, 0.0])


def test_overlapping_payload_changes_are_refused():
    with pytest.raises(ParameterError):
        PayloadSchedule(0.0, (PayloadChange(10.0, 27.0, 5.0), PayloadChange(12.0, 0.0, 1.0)))
    with pytest.raises(ParameterError):
        PayloadSchedule(math.inf)


@pytest.mark.parametrize("shape", ["linear", "smooth"])
def test_the_default_lift_respects_the_rigs_motion_limits(shape):
    from pamcore.motion import MotionLimits, check_motion

    check_motion(lift_hold_return(shape=shape), MotionLimits())  # raises if not
    assert math.degrees(lift_hold_return(shape=shape).peak_rate()) == pytest.approx(
        {"linear": 14.0, "smooth": 26.25}[shape], abs=1e-9
    )
