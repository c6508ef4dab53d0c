"""Motion limits of the rig, checked on the trajectory itself (not on what its spec claims).

One set of limits serves the service's schemas, the supervisor's second line and the offline
simulator, so what the rig refuses the simulator refuses too. Angles in rad, times in s.

Rates are checked twice, independently: from each segment's closed form (peak of a linear ramp
delta/T, of the quintic 1.875 delta/T; peak acceleration of the quintic 10/sqrt(3) delta/T^2), and
from the sampled reference at the control period (largest |d theta| / dt), which also catches a
jump between segments. A linear ramp's corner is a jump in rate, not an acceleration: its size is
bounded by the rate limit. A step (a segment of zero duration that moves) is refused: the rig
cannot move in no time. A cubic (constant jerk, pamcore.planning's pieces) has its exact peaks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcore.params import ParameterError, bounded, check_bounds
from pamcore.trajectory import Trajectory

QUINTIC_PEAK_RATE = 1.875  # x delta/T
QUINTIC_PEAK_ACCEL = 10.0 / math.sqrt(3.0)  # x delta/T^2
_TOLERANCE = 1e-6  # relative: rounding of the sampled difference


@dataclass(frozen=True, kw_only=True)
class MotionLimits:
    # the paper's lift (70 deg in 5 s) is 14 deg/s linear and 26.3 deg/s at the quintic's peak
    max_rate_rad_s: float = bounded(math.radians(30.0), "rad/s", 0.01, 1.5, "fastest reference the rig may follow")
    max_accel_rad_s2: float = bounded(math.radians(60.0), "rad/s^2", 0.01, 10.0, "largest reference acceleration")
    min_segment_s: float = bounded(0.1, "s", 1e-3, 10.0, "shortest ramp or phase: below this is not a duration")

    def __post_init__(self) -> None:
        check_bounds(self)


class MotionLimitError(ParameterError):
    """The trajectory asks for more than the rig's motion limits allow."""


def peak_rates(trajectory: Trajectory) -> tuple[float, float]:
    """(peak |rate| [rad/s], peak |acceleration| [rad/s^2]) from the segments' closed forms; a step is inf."""
    rate = accel = 0.0
    for seg in trajectory.segments:
        delta = abs(seg.to_rad - seg.from_rad)
        span = seg.end_s - seg.start_s
        if delta == 0.0:
            continue
        if seg.shape == "step" or span <= 0.0:
            return math.inf, math.inf
        if seg.shape == "cubic":
            seg_rate, seg_accel = seg.cubic_peaks()
            rate, accel = max(rate, seg_rate), max(accel, seg_accel)
        elif seg.shape == "linear":
            rate = max(rate, delta / span)
        else:
            rate = max(rate, QUINTIC_PEAK_RATE * delta / span)
            accel = max(accel, QUINTIC_PEAK_ACCEL * delta / span**2)
    return rate, accel


def sampled_peak_rate(trajectory: Trajectory, dt: float) -> float:
    """Largest |d theta_d| / dt over the whole reference sampled at the control period."""
    t = np.arange(0.0, trajectory.duration_s + dt, dt)
    pos, _, _ = trajectory.sample(t)
    return float(np.max(np.abs(np.diff(pos)))) / dt if len(pos) > 1 else 0.0


def check_motion(trajectory: Trajectory, limits: MotionLimits, dt: float = 1e-3) -> None:
    """Raise MotionLimitError naming the limit the trajectory breaks."""
    for k, seg in enumerate(trajectory.segments):
        span = seg.end_s - seg.start_s
        # a cubic is a piece of a planned motion, continuous in rate and acceleration with its neighbours:
        # short, it is no step in disguise (the sampled rate below still sees any jump)
        if seg.to_rad != seg.from_rad and span < limits.min_segment_s and seg.shape != "cubic":
            raise MotionLimitError(
                f"segments[{k}]",
                f"moves {math.degrees(abs(seg.to_rad - seg.from_rad)):.1f} deg in {span:.3g} s: "
                f"a ramp lasts at least {limits.min_segment_s} s",
            )
    for phase in trajectory.phases:
        if phase.end_s - phase.start_s < limits.min_segment_s:
            raise MotionLimitError(
                f"phases.{phase.name}", f"lasts {phase.end_s - phase.start_s:.3g} s, less than {limits.min_segment_s} s"
            )
    rate, accel = peak_rates(trajectory)
    sampled = sampled_peak_rate(trajectory, dt)
    worst = max(rate, sampled)
    if worst > limits.max_rate_rad_s * (1.0 + _TOLERANCE):
        raise MotionLimitError(
            "rate",
            f"peak rate {math.degrees(worst):.1f} deg/s is over the rig's limit of "
            f"{math.degrees(limits.max_rate_rad_s):.1f} deg/s",
        )
    if accel > limits.max_accel_rad_s2 * (1.0 + _TOLERANCE):
        raise MotionLimitError(
            "acceleration",
            f"peak acceleration {math.degrees(accel):.1f} deg/s^2 is over the rig's limit of "
            f"{math.degrees(limits.max_accel_rad_s2):.1f} deg/s^2",
        )
