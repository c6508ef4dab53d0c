"""Reference trajectories (theta_d with analytic rate and acceleration) and payload schedules.

Angles in rad, times in s. A trajectory is a chain of segments; each segment moves from one angle
to the next with a linear ramp (the paper's), a quintic smooth ramp, a step, or a cubic: a piece of
constant jerk from a given rate and acceleration (the pieces of a planned motion, pamcore.planning).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pamcore.params import ParameterError

Shape = Literal["linear", "smooth", "step", "cubic"]
SHAPES = ("linear", "smooth", "step", "cubic")
_CUBIC_END_TOLERANCE_RAD = 1e-9


@dataclass(frozen=True)
class Phase:
    name: str
    start_s: float
    end_s: float


@dataclass(frozen=True)
class Segment:
    start_s: float
    end_s: float
    from_rad: float
    to_rad: float
    shape: Shape
    # a cubic's rate and acceleration at its start and its constant jerk (the other shapes ignore them)
    rate_rad_s: float = 0.0
    accel_rad_s2: float = 0.0
    jerk_rad_s3: float = 0.0

    def cubic_at(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A cubic's (angle, rate, acceleration) at tau seconds into it."""
        v0, a0, j = self.rate_rad_s, self.accel_rad_s2, self.jerk_rad_s3
        pos = self.from_rad + tau * (v0 + tau * (a0 / 2.0 + tau * j / 6.0))
        return pos, v0 + tau * (a0 + tau * j / 2.0), a0 + j * tau

    def cubic_peaks(self) -> tuple[float, float]:
        """A cubic's largest |rate| and |acceleration| over its span: at its ends, or where the rate turns."""
        span = self.end_s - self.start_s
        candidates = [0.0, span]
        if self.jerk_rad_s3 != 0.0:
            turn = -self.accel_rad_s2 / self.jerk_rad_s3
            if 0.0 < turn < span:
                candidates.append(turn)
        _, vel, acc = self.cubic_at(np.array(candidates))
        return float(np.max(np.abs(vel))), float(np.max(np.abs(acc)))


def _check_finite(name: str, value: float) -> None:
    if not math.isfinite(value):
        raise ParameterError(name, "must be finite")


class Trajectory:
    """Piecewise reference over [0, duration]; the last angle holds after the last segment."""

    def __init__(self, segments: list[Segment], phases: list[Phase], duration_s: float) -> None:
        if not segments:
            raise ParameterError("segments", "a trajectory needs at least one segment")
        if not math.isfinite(duration_s) or duration_s <= 0:
            raise ParameterError("duration_s", "must be a positive finite time")
        for k, seg in enumerate(segments):
            for name in ("start_s", "end_s", "from_rad", "to_rad"):
                _check_finite(f"segments[{k}].{name}", getattr(seg, name))
            if seg.end_s < seg.start_s:
                raise ParameterError(f"segments[{k}]", "ends before it starts")
            if seg.shape not in SHAPES:
                raise ParameterError(f"segments[{k}].shape", f"must be one of {SHAPES}")
            if k and seg.start_s < segments[k - 1].end_s - 1e-12:
                raise ParameterError(f"segments[{k}]", "overlaps the previous segment")
            for name in ("rate_rad_s", "accel_rad_s2", "jerk_rad_s3"):
                _check_finite(f"segments[{k}].{name}", getattr(seg, name))
            if seg.shape == "cubic":
                end, _, _ = seg.cubic_at(np.array([seg.end_s - seg.start_s]))
                if abs(float(end[0]) - seg.to_rad) > _CUBIC_END_TOLERANCE_RAD:
                    raise ParameterError(f"segments[{k}]", "a cubic must end at its to_rad")
        self.segments = tuple(segments)
        self.phases = tuple(phases)
        self.duration_s = duration_s

    @property
    def start_rad(self) -> float:
        return self.segments[0].from_rad

    def sample(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(theta_d, omega_d, alpha_d) at times t."""
        t = np.asarray(t, dtype=float)
        pos = np.full_like(t, self.segments[0].from_rad)
        vel = np.zeros_like(t)
        acc = np.zeros_like(t)
        for seg in self.segments:
            after = t >= seg.end_s
            pos[after] = seg.to_rad
            inside = (t >= seg.start_s) & (t < seg.end_s)
            if not np.any(inside) or seg.shape == "step":
                if seg.shape == "step":
                    pos[t >= seg.start_s] = seg.to_rad
                continue
            span = seg.end_s - seg.start_s
            if seg.shape == "cubic":
                pos[inside], vel[inside], acc[inside] = seg.cubic_at(t[inside] - seg.start_s)
                continue
            tau = (t[inside] - seg.start_s) / span
            delta = seg.to_rad - seg.from_rad
            if seg.shape == "linear":
                pos[inside] = seg.from_rad + delta * tau
                vel[inside] = delta / span
            else:
                pos[inside] = seg.from_rad + delta * tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
                vel[inside] = delta / span * 30.0 * tau**2 * (1.0 - tau) ** 2
                acc[inside] = delta / span**2 * 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
        return pos, vel, acc

    def peak_rate(self) -> float:
        """Largest |omega_d| [rad/s] of the ramps (steps excluded)."""
        peak = 0.0
        for seg in self.segments:
            span = seg.end_s - seg.start_s
            if seg.shape == "step" or span <= 0:
                continue
            if seg.shape == "cubic":
                peak = max(peak, seg.cubic_peaks()[0])
                continue
            factor = 1.0 if seg.shape == "linear" else 1.875
            peak = max(peak, factor * abs(seg.to_rad - seg.from_rad) / span)
        return peak

    def angle_range(self) -> tuple[float, float]:
        angles = [s.from_rad for s in self.segments] + [s.to_rad for s in self.segments]
        return min(angles), max(angles)

    def phase(self, name: str) -> Phase:
        for ph in self.phases:
            if ph.name == name:
                return ph
        raise KeyError(name)


def lift_hold_return(
    *,
    rest_deg: float = 10.0,
    hold_deg: float = 80.0,
    rest_s: float = 5.0,
    lift_s: float = 5.0,
    hold_s: float = 5.0,
    return_s: float = 5.0,
    final_rest_s: float = 5.0,
    shape: Shape = "linear",
) -> Trajectory:
    """The paper's lift-hold-return (default: 10 -> 80 -> 10 deg, 5-s segments, 25 s)."""
    for name, value in (
        ("rest_s", rest_s),
        ("lift_s", lift_s),
        ("hold_s", hold_s),
        ("return_s", return_s),
        ("final_rest_s", final_rest_s),
    ):
        _check_finite(name, value)
        if value <= 0:
            raise ParameterError(name, "must be positive")
    if shape == "step":
        raise ParameterError("shape", "lift-hold-return ramps are linear or smooth")
    rest, hold = math.radians(rest_deg), math.radians(hold_deg)
    t1 = rest_s
    t2 = t1 + lift_s
    t3 = t2 + hold_s
    t4 = t3 + return_s
    t5 = t4 + final_rest_s
    segments = [Segment(t1, t2, rest, hold, shape), Segment(t3, t4, hold, rest, shape)]
    phases = [
        Phase("rest", 0.0, t1),
        Phase("lift", t1, t2),
        Phase("hold", t2, t3),
        Phase("return", t3, t4),
        Phase("final_rest", t4, t5),
    ]
    return Trajectory(segments, phases, t5)


def steps(
    *, initial_deg: float, steps_deg: list[tuple[float, float]], duration_s: float, ramp_s: float = 0.0
) -> Trajectory:
    """Changes of theta_d at [(time_s, angle_deg), ...] after an initial angle.

    ramp_s 0: ideal steps (for analysis offline; the rig refuses them); > 0: each change is a linear
    ramp of that duration starting at its time, as the rig runs them.
    """
    _check_finite("initial_deg", initial_deg)
    _check_finite("ramp_s", ramp_s)
    if ramp_s < 0:
        raise ParameterError("ramp_s", "must be >= 0")
    current = math.radians(initial_deg)
    segments = [Segment(0.0, 0.0, current, current, "step")]
    phases = []
    last_t = 0.0
    for k, (t, angle_deg) in enumerate(steps_deg):
        _check_finite(f"steps[{k}].time_s", t)
        _check_finite(f"steps[{k}].angle_deg", angle_deg)
        if t <= last_t or t + ramp_s > duration_s:
            raise ParameterError(f"steps[{k}].time_s", "step times must rise inside the run")
        if t < segments[-1].end_s:
            raise ParameterError(f"steps[{k}].time_s", f"starts before the previous {ramp_s} s ramp ends")
        target = math.radians(angle_deg)
        segments.append(Segment(t, t + ramp_s, current, target, "linear" if ramp_s > 0 else "step"))
        phases.append(Phase(f"level_{k}", last_t, t))
        current, last_t = target, t
    phases.append(Phase(f"level_{len(steps_deg)}", last_t, duration_s))
    return Trajectory(segments, phases, duration_s)


def waypoints(*, points: list[tuple[float, float]], shape: Shape = "smooth", hold_after_s: float = 0.0) -> Trajectory:
    """Pass through [(time_s, angle_deg), ...]; linear or smooth (zero rate at each point) between them."""
    if len(points) < 2:
        raise ParameterError("points", "needs at least two waypoints")
    if shape == "step":
        raise ParameterError("shape", "waypoints move linearly or smoothly")
    for k, (t, a) in enumerate(points):
        _check_finite(f"points[{k}].time_s", t)
        _check_finite(f"points[{k}].angle_deg", a)
        if k and t <= points[k - 1][0]:
            raise ParameterError(f"points[{k}].time_s", "waypoint times must rise")
    if points[0][0] != 0.0:
        raise ParameterError("points[0].time_s", "the first waypoint is at time 0")
    segments = []
    phases = []
    for k in range(len(points) - 1):
        (t0, a0), (t1, a1) = points[k], points[k + 1]
        segments.append(Segment(t0, t1, math.radians(a0), math.radians(a1), shape))
        phases.append(Phase(f"segment_{k}", t0, t1))
    end = points[-1][0] + hold_after_s
    if hold_after_s > 0:
        phases.append(Phase("final_hold", points[-1][0], end))
    return Trajectory(segments, phases, end)


@dataclass(frozen=True)
class PayloadChange:
    """From time_s the payload ramps linearly to payload_kg over ramp_s (0: an instant step)."""

    time_s: float
    payload_kg: float
    ramp_s: float = 2.0


@dataclass(frozen=True)
class PayloadSchedule:
    initial_kg: float
    changes: tuple[PayloadChange, ...] = ()

    def __post_init__(self) -> None:
        _check_finite("initial_kg", self.initial_kg)
        if self.initial_kg < 0:
            raise ParameterError("initial_kg", "must be >= 0")
        last = -math.inf
        for k, c in enumerate(self.changes):
            for name in ("time_s", "payload_kg", "ramp_s"):
                _check_finite(f"changes[{k}].{name}", getattr(c, name))
            if c.payload_kg < 0 or c.ramp_s < 0 or c.time_s < 0:
                raise ParameterError(f"changes[{k}]", "time, payload and ramp must be >= 0")
            if c.time_s < last:
                raise ParameterError(f"changes[{k}].time_s", "changes must not overlap")
            last = c.time_s + c.ramp_s

    def sample(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        mass = np.full_like(t, self.initial_kg)
        current = self.initial_kg
        for c in self.changes:
            frac = np.clip((t - c.time_s) / c.ramp_s, 0.0, 1.0) if c.ramp_s > 0 else (t >= c.time_s).astype(float)
            mass = np.where(t >= c.time_s, current + frac * (c.payload_kg - current), mass)
            current = c.payload_kg
        return mass
