"""Planned motions: the shortest lift and return within rate, acceleration and jerk limits and within
what the valve and the supply can deliver at the payload.

Each move is the time-optimal rest-to-rest profile under symmetric bounds on rate v, acceleration a and
jerk j (the "double S" of Biagiotti & Melchiorri, Trajectory Planning for Automatic Machines and Robots,
2008, section 3.4): up to seven pieces of constant jerk +j, 0, -j, 0 (cruise), -j, 0, +j. Which of v, a
and j bind depends on the distance; every piece is a pamcore.trajectory cubic segment, so the reference
is continuous in angle, rate and acceleration, and pamcore.motion checks it on its closed form.

The jerk limit, 120 deg/s^3 (JERK_LIMIT_DEG_S3): it takes the acceleration from 0 to the rig's 60 deg/s^2
in 0.5 s, which is about five times the fill time constant of the muscles at mid-stroke (pamcore.statics
fill_time: 0.05-0.1 s), so the pressure, which sets the torque, can follow the demanded acceleration as it
changes instead of lagging it into overshoot; at the 0.5-m link's tip it is 1.0 m/s^3, the order that
passenger lifts keep to for a standing person's comfort.

The valve and the supply: moving along the holding pressure p_h(theta) at rate omega needs the mass flow
(eq 3 with dp/dt = dp_h/dtheta omega)
    m_dot = (V dp_h/dtheta + alpha_V P dV/dtheta) omega / (alpha RT),
which the fully open valve delivers from the supply into the muscles (lift) or from them to the
atmosphere (return) only up to its orifice flow at that pressure (pamcore.valve). The planned rate is at
most VALVE_FRACTION of that flow's rate at the worst angle of the move, leaving the rest of the valve's
opening to the feedback. All from the controllers' model (pamcore.plant.nominal_model), so that a stored
plan rebuilds the same reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcore import layout as ix
from pamcore.arm import joint_geometry
from pamcore.muscle import muscle_state
from pamcore.params import ParameterError
from pamcore.plant import PlantParams
from pamcore.statics import hold_pressure
from pamcore.trajectory import Phase, Segment, Trajectory
from pamcore.valve import COMMAND_LIMIT_V, valve_flows

JERK_LIMIT_DEG_S3 = 120.0
VALVE_FRACTION = 0.5
_PATH_SAMPLES = 41  # angles along a move where the valve's rate is worked out
_TINY_S = 1e-12


@dataclass(frozen=True)
class MoveLimits:
    """Bounds of one move [rad/s, rad/s^2, rad/s^3]; jerk inf: no jerk limit (acceleration may jump)."""

    rate: float
    accel: float
    jerk: float = math.radians(JERK_LIMIT_DEG_S3)

    def __post_init__(self) -> None:
        for name in ("rate", "accel", "jerk"):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0.0 or (name != "jerk" and math.isinf(value)):
                raise ParameterError(name, "must be positive (and finite, but for the jerk)")


@dataclass(frozen=True)
class Profile:
    """A rest-to-rest move over |distance| as pieces (duration [s], jerk [rad/s^3]) and the peak it reaches."""

    distance: float
    pieces: tuple[tuple[float, float], ...]
    peak_rate: float
    peak_accel: float

    @property
    def duration_s(self) -> float:
        return sum(d for d, _ in self.pieces)


def profile(distance: float, limits: MoveLimits) -> Profile:
    """The time-optimal double-S over |distance| [rad] under the limits (signed by distance's sign)."""
    d = abs(distance)
    v, a, j = limits.rate, limits.accel, limits.jerk
    if d == 0.0:
        return Profile(distance, (), 0.0, 0.0)
    # the top rate the distance allows: where accelerating to it and braking from it cover it exactly
    if _accel_distance(v, a, j) * 2.0 > d:
        if d >= 2.0 * a**3 / j**2:  # the acceleration limit is still reached on the way
            v = a / 2.0 * (-a / j + math.sqrt((a / j) ** 2 + 4.0 * d / a))
        else:
            v = (d * math.sqrt(j) / 2.0) ** (2.0 / 3.0)
    if v * j >= a * a:
        t_jerk, a_peak = a / j, a
    else:
        t_jerk = math.sqrt(v / j)
        a_peak = j * t_jerk
    t_accel = v / a_peak + t_jerk  # the whole speeding-up (jerk, constant acceleration, jerk)
    cruise = max(d / v - t_accel, 0.0)
    hold_accel = max(t_accel - 2.0 * t_jerk, 0.0)
    sign = 1.0 if distance > 0 else -1.0
    jerk = sign * j if math.isfinite(j) else 0.0
    if math.isinf(j):  # no jerk limit: the acceleration steps between +a, 0 and -a
        pieces = [(hold_accel, 0.0), (cruise, 0.0), (hold_accel, 0.0)]
    else:
        pieces = [
            (t_jerk, jerk),
            (hold_accel, 0.0),
            (t_jerk, -jerk),
            (cruise, 0.0),
            (t_jerk, -jerk),
            (hold_accel, 0.0),
            (t_jerk, jerk),
        ]
    return Profile(distance, tuple(pieces), v, a_peak)


def _accel_distance(v: float, a: float, j: float) -> float:
    """Distance covered speeding up from rest to v at the limits."""
    if v * j >= a * a:
        return v / 2.0 * (v / a + a / j)
    return v * math.sqrt(v / j)


def minimal_time(distance: float, limits: MoveLimits) -> float:
    return profile(distance, limits).duration_s


def move_segments(from_rad: float, to_rad: float, start_s: float, limits: MoveLimits) -> list[Segment]:
    """The move as cubic segments from start_s; the last ends exactly at to_rad."""
    prof = profile(to_rad - from_rad, limits)
    sign = 1.0 if to_rad >= from_rad else -1.0
    jump = math.isinf(limits.jerk)
    segments: list[Segment] = []
    t, pos, vel, acc = start_s, from_rad, 0.0, 0.0
    for k, (duration, jerk) in enumerate(prof.pieces):
        if jump:  # the acceleration of each piece of a pure rate/acceleration profile: +a, 0, -a
            acc = sign * prof.peak_accel * (1.0, 0.0, -1.0)[k]
        if duration <= _TINY_S:
            continue
        end_pos = pos + duration * (vel + duration * (acc / 2.0 + duration * jerk / 6.0))
        segments.append(Segment(t, t + duration, pos, end_pos, "cubic", vel, acc, jerk))
        t, pos = t + duration, end_pos
        vel, acc = vel + duration * (acc + duration * jerk / 2.0), acc + jerk * duration
    if segments:  # rounding over the pieces: the move ends where it was asked to, within 1e-9 rad
        last = segments[-1]
        segments[-1] = Segment(
            last.start_s,
            last.end_s,
            last.from_rad,
            to_rad,
            "cubic",
            last.rate_rad_s,
            last.accel_rad_s2,
            last.jerk_rad_s3,
        )
    return segments


EMPTY_GAUGE_PA = 1e3  # below this holding pressure (about 0.6 deg above the stop at 0 kg) the valve sets no rate


def valve_rate_limit(params: PlantParams, from_rad: float, to_rad: float, payload_kg: float) -> float:
    """The fastest rate [rad/s] the fully open valve keeps the muscles on the holding pressure at, along
    the move from from_rad to to_rad (lifting: filling from the supply; lowering: venting to atmosphere)."""
    p = params.pack()
    lifting = to_rad > from_rad
    extending = 0.0 if lifting else 1.0
    rt = p[ix.GAS_R] * p[ix.TEMPERATURE]
    step = 1e-4
    slowest = math.inf
    for theta in np.linspace(from_rad, to_rad, _PATH_SAMPLES):
        p_hold = hold_pressure(params, theta, payload_kg, extending)
        if p_hold < EMPTY_GAUGE_PA:
            # at the joint's stop the muscles hold next to nothing, and next to nothing can vent: the
            # rate there tends to 0 and the plan to forever (a 0-deg rest planned 19e6 s); the last
            # fraction of a degree onto the stop is gravity's, not the valve's
            continue
        slope = (
            hold_pressure(params, theta + step, payload_kg, extending)
            - hold_pressure(params, theta - step, payload_kg, extending)
        ) / (2.0 * step)
        dl, moment_arm = joint_geometry(theta, p)
        volume, dv_dl = muscle_state(dl, p)[3:5]
        dv_dtheta = -dv_dl * moment_arm  # as the plant's volume rate has it (pamcore.plant)
        pressure = p_hold + p[ix.P_ATM]
        need = volume * slope + p[ix.ALPHA_VOLUME] * pressure * dv_dtheta  # x omega / RT: the flow's demand
        if need <= 0.0:
            continue  # here the move needs no flow that way
        if lifting:
            flow = p[ix.ALPHA_IN] * valve_flows(COMMAND_LIMIT_V, pressure, p)[0]
        else:
            flow = p[ix.ALPHA_OUT] * valve_flows(-COMMAND_LIMIT_V, pressure, p)[1]
        slowest = min(slowest, rt * flow / need)
    return slowest


@dataclass(frozen=True)
class Plan:
    trajectory: Trajectory
    lift_rate_rad_s: float  # the rate each move is planned at (the lower of the limit and the valve's)
    return_rate_rad_s: float
    valve_lift_rad_s: float  # VALVE_FRACTION of what the open valve delivers at the worst angle
    valve_return_rad_s: float
    lift_s: float
    return_s: float
    binding_lift: str  # "rate", "acceleration", "jerk" or "valve": what sets the lift's duration
    binding_return: str


def _binding(prof: Profile, limits: MoveLimits, valve_bound: bool) -> str:
    if prof.peak_rate >= limits.rate * (1 - 1e-9):
        return "valve" if valve_bound else "rate"
    if prof.peak_accel >= limits.accel * (1 - 1e-9):
        return "acceleration"
    return "jerk"


def plan_lift_hold_return(
    model: PlantParams,
    *,
    rest_rad: float,
    hold_rad: float,
    payload_kg: float,
    rate_rad_s: float,
    accel_rad_s2: float,
    jerk_rad_s3: float = math.radians(JERK_LIMIT_DEG_S3),
    rest_s: float = 5.0,
    hold_s: float = 5.0,
    final_rest_s: float = 5.0,
) -> Plan:
    """rest -> hold -> rest, each move the shortest within the limits and the valve's rate at the payload."""
    for name, value in (("rest_s", rest_s), ("hold_s", hold_s), ("final_rest_s", final_rest_s)):
        if not (math.isfinite(value) and value > 0):
            raise ParameterError(name, "must be a positive finite time")
    if not all(math.isfinite(x) for x in (rest_rad, hold_rad, payload_kg)):
        raise ParameterError("angles", "must be finite")
    if abs(hold_rad - rest_rad) < math.radians(0.5):
        raise ParameterError("hold_angle_deg", "must differ from the rest angle by at least 0.5 deg")
    valve_up = VALVE_FRACTION * valve_rate_limit(model, rest_rad, hold_rad, payload_kg)
    valve_down = VALVE_FRACTION * valve_rate_limit(model, hold_rad, rest_rad, payload_kg)
    up = MoveLimits(min(rate_rad_s, valve_up), accel_rad_s2, jerk_rad_s3)
    down = MoveLimits(min(rate_rad_s, valve_down), accel_rad_s2, jerk_rad_s3)
    lift = move_segments(rest_rad, hold_rad, rest_s, up)
    lift_s = lift[-1].end_s - rest_s
    t_hold = rest_s + lift_s + hold_s
    back = move_segments(hold_rad, rest_rad, t_hold, down)
    return_s = back[-1].end_s - t_hold
    end = t_hold + return_s + final_rest_s
    phases = [
        Phase("rest", 0.0, rest_s),
        Phase("lift", rest_s, rest_s + lift_s),
        Phase("hold", rest_s + lift_s, t_hold),
        Phase("return", t_hold, t_hold + return_s),
        Phase("final_rest", t_hold + return_s, end),
    ]
    lift_profile = profile(hold_rad - rest_rad, up)
    back_profile = profile(rest_rad - hold_rad, down)
    return Plan(
        trajectory=Trajectory(lift + back, phases, end),
        lift_rate_rad_s=up.rate,
        return_rate_rad_s=down.rate,
        valve_lift_rad_s=valve_up,
        valve_return_rad_s=valve_down,
        lift_s=lift_s,
        return_s=return_s,
        binding_lift=_binding(lift_profile, up, valve_up < rate_rad_s),
        binding_return=_binding(back_profile, down, valve_down < rate_rad_s),
    )
