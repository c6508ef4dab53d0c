"""The cascade controller (docs/model.md §9): an outer angle loop that asks for a torque, an inner loop on
the measured pressure that delivers it through the inverse valve model (eq 13-14).

Outer loop (computed torque on the controller's model, with an online payload estimate):
    a_cmd = theta_dd_d + w_n^2 e + 2 zeta w_n e_dot
    tau_d = M(m) a_cmd + G(theta_d, m) + friction(theta_dot_d) + tau_I,  m = told payload + dm
    tau_I' = M(m) w_n^2 (2 pi f_I) e           (the model's force and friction errors)
    dm'    = gamma e sin(theta_d)              (a payload the model was not told: the gravity regressor)
Reference shaping (the arm cannot step its rate as a linear ramp's start asks, and the catch-up that follows
overshoots: twice the ramp's rate): the loops track r, critically damped at 2 pi f_s on the reference with its
rate and acceleration fed forward, its acceleration bounded,
    r'' = clamp(theta_d'' + w_s^2 (theta_d - r) + 2 w_s (theta_d' - r'), +-a_max)
which follows a ramp without a lag and a smooth one all but exactly.
The model's branch (eq 4 rising, eq 7 lowering) and friction switch with the reference's rate; when a motion
starts they follow it with a time constant (onset_s), when it stops at once, as the plant's own follow the
arm's speed (a step of the feedforward pressure at a ramp's start flung the arm to twice the ramp's rate).
Inner loop (the rig's pressure answers in tens of ms, its angle in hundreds, Fig 15):
    P_d = eq 12 of tau_d, P_ff = eq 12 of the model torque at the reference alone
    P_dot = d/dt P_ff + k_P (P_d - P_measured) -> mass flow (eq 13) -> valve command (eq 14, §5 inverted)

The gain and state slots continue the kernel's (pamcore/controllers/kernel.py), which dispatches here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pamcore import layout as ix
from pamcore.arm import friction_torque, gravity_torque, joint_geometry, total_inertia
from pamcore.muscle import muscle_state
from pamcore.plant import extension_weight, group_torque, pressure_for_group_torque
from pamcore.pointer import Borrowed
from pamcore.valve import COMMAND_LIMIT_V, command_for_mass_flow, valve_flows

# the kernel's slots this module shares (kernel.py imports this module and checks that they agree)
G_OUTPUT_CUTOFF = 9
G_RATE_CUTOFF = 10
S_OUTPUT = 1

# gain slots, after the kernel's 12
G_BANDWIDTH = 12  # Hz, natural frequency of the outer loop
G_DAMPING = 13  # zeta of the outer loop
G_INTEGRAL = 14  # Hz, corner of the torque integral
G_PRESSURE = 15  # 1/s, inner pressure-loop gain
G_ADAPTATION = 16  # kg/(rad s), payload adaptation rate
G_PRESSURE_CUTOFF = 17  # Hz, low-pass of the measured pressure
G_INERTIA_FLOOR = 18  # kg m^2, least inertia the outer loop's feedback is scaled by
G_ONSET = 19  # s, time constant the model's branch (eq 4 / eq 7) and friction follow a starting motion by
G_SHAPING = 20  # Hz, natural frequency of the reference's shaping (0: none)
G_SHAPING_ACCEL = 21  # deg/s^2, bound on the shaped reference's acceleration
G_END = 22

# state slots, after the kernel's 8
S_TORQUE_INTEGRAL = 8  # N m
S_PAYLOAD_DELTA = 9  # kg, added to the payload the controller is told
S_PRESSURE_FF = 10  # Pa gauge, last tick's feedforward pressure
S_PRESSURE_FF_RATE = 11  # Pa/s, its low-passed derivative
S_PRESSURE = 12  # Pa gauge, low-passed measured pressure
S_CASCADE_PRIMED = 13
S_TOLD = 14  # kg, the payload the controller was told last tick
S_EXTENDING = 15  # the model's branch weight (0: eq 4, 1: eq 7), following the reference's rate
S_FRICTION = 16  # N m, the model's friction at the reference's rate, following it likewise
S_REF = 17  # rad, the shaped reference
S_REF_RATE = 18  # rad/s
S_GAP_RATE = 19  # rad/s, (omega_d - shaped rate) low-passed as the error rate is
S_END = 20

# an estimate is kept within what the arm could ever hold (pamcore.statics: 59 kg at 90 deg on the supply)
PAYLOAD_CEILING_KG = 80.0


@njit(cache=True, inline="always")
def _coefficient(cutoff_hz: float, dt: float) -> float:
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (tau + dt)


@njit(cache=True, inline="always")
def _coefficient_or_one(time_constant_s: float, dt: float) -> float:
    return dt / (time_constant_s + dt) if time_constant_s > 0.0 else 1.0


@njit(cache=True, inline="always")
def _onset(target: float, last: float, coefficient: float) -> float:
    """A term of the model that the reference's rate switches (the branch, the friction), followed slowly
    away from its value at rest and at once back towards it: the plant's own switches with the arm's
    speed, which lags the reference's when a motion starts and follows it when the arm stops."""
    if target * last < 0.0:
        last = 0.0
    if abs(target) <= abs(last):
        return target
    return last + coefficient * (target - last)


@njit(cache=True, inline="always")
def _payload(told_kg: float, s: Borrowed) -> float:
    return min(max(told_kg + s[S_PAYLOAD_DELTA], 0.0), PAYLOAD_CEILING_KG)


@njit(cache=True, inline="always")
def _mass_flow(p_dot: float, p_gauge: float, volume: float, volume_rate: float, model: Borrowed) -> float:
    """Eq 13: the mass flow that makes the pressure change at p_dot while the volume changes."""
    numerator = p_dot * volume + model[ix.ALPHA_VOLUME] * (p_gauge + model[ix.P_ATM]) * volume_rate
    alpha = model[ix.ALPHA_IN] if numerator > 0.0 else model[ix.ALPHA_OUT]
    return numerator / (model[ix.GAS_R] * model[ix.TEMPERATURE] * alpha)


@njit(cache=True, inline="always")
def _pressure(torque: float, extending: float, moment_arm: float, shape: tuple, model: Borrowed) -> float:
    ideal, bracket, elastic = shape
    p = pressure_for_group_torque(torque, extending, moment_arm, ideal, bracket, elastic, model)
    return min(max(p, 0.0), model[ix.P_SUPPLY_ABS] - model[ix.P_ATM])


@njit(cache=True, inline="always")
def _outer(
    g: Borrowed, model: Borrowed, theta_d: float, friction: float, alpha_d: float, error: float, rate: float, m: float
) -> tuple[float, float]:
    """(model torque at the reference, torque the outer loop asks for before its integral) [N m]."""
    w = 2.0 * math.pi * g[G_BANDWIDTH]
    tau_ff = total_inertia(m, model) * alpha_d + gravity_torque(theta_d, m, model) + friction
    # the feedback acts on an inertia no lighter than the floor: an empty arm's own is too light a scale
    # against its Coulomb friction (0.58 kg m^2 x w_n^2 leaves a 2-deg dead zone to 2 N m)
    inertia = max(total_inertia(m, model), g[G_INERTIA_FLOOR])
    return tau_ff, tau_ff + inertia * (w * w * error + 2.0 * g[G_DAMPING] * w * rate)


@njit(cache=True, inline="always")
def command(
    g: Borrowed,
    s: Borrowed,
    model: Borrowed,
    dt: float,
    theta_d: float,
    omega_d: float,
    alpha_d: float,
    pressure_gauge: float,
    payload_kg: float,
    error: float,
    error_rate: float,
    terms: Borrowed,
) -> float:
    """One tick of the cascade; writes the telemetry terms (p/i/d: torques have no volts, so 0) and returns u."""
    if s[S_CASCADE_PRIMED] == 0.0:
        # from rest, or after a reset: hold the pressure found (a closed valve), as every controller starts
        _prime(g, s, model, 0.0, theta_d, omega_d, alpha_d, pressure_gauge, payload_kg, error, 0.0)
    if payload_kg != s[S_TOLD]:
        # a newly told payload (an online estimate fed to the model) moves the prior, not the estimate: the
        # estimate has already taken up what the told payload lacked, and counting it twice would jump
        s[S_PAYLOAD_DELTA] -= payload_kg - s[S_TOLD]
        s[S_TOLD] = payload_kg
    if g[G_SHAPING] > 0.0:
        # the loops below track the shaped reference: the error and its rate are taken from it
        wf = 2.0 * math.pi * g[G_SHAPING]
        bound = math.radians(g[G_SHAPING_ACCEL])
        a = alpha_d + wf * wf * (theta_d - s[S_REF]) + 2.0 * wf * (omega_d - s[S_REF_RATE])
        a = min(max(a, -bound), bound)
        s[S_GAP_RATE] += _coefficient(g[G_RATE_CUTOFF], dt) * ((omega_d - s[S_REF_RATE]) - s[S_GAP_RATE])
        error -= theta_d - s[S_REF]
        error_rate -= s[S_GAP_RATE]
        theta_d, omega_d, alpha_d = s[S_REF], s[S_REF_RATE], a
        # this tick tracks where the shaping stands (after a start or a switch: the reference itself)
        s[S_REF] += s[S_REF_RATE] * dt
        s[S_REF_RATE] += a * dt
    m = _payload(payload_kg, s)
    onset = _coefficient_or_one(g[G_ONSET], dt)
    s[S_EXTENDING] = 0.5 + _onset(extension_weight(omega_d, model) - 0.5, s[S_EXTENDING] - 0.5, onset)
    s[S_FRICTION] = _onset(friction_torque(omega_d, model), s[S_FRICTION], onset)
    extending = s[S_EXTENDING]
    tau_ff, tau_pd = _outer(g, model, theta_d, s[S_FRICTION], alpha_d, error, error_rate, m)
    tau = tau_pd + s[S_TORQUE_INTEGRAL]
    dl, moment_arm = joint_geometry(theta_d, model)
    ideal, bracket, elastic, volume, dv_dl = muscle_state(dl, model)
    p_ff = _pressure(tau_ff, extending, moment_arm, (ideal, bracket, elastic), model)
    p_d = _pressure(tau, extending, moment_arm, (ideal, bracket, elastic), model)
    rate_gain = _coefficient(g[G_RATE_CUTOFF], dt)
    s[S_PRESSURE_FF_RATE] += rate_gain * ((p_ff - s[S_PRESSURE_FF]) / dt - s[S_PRESSURE_FF_RATE])
    s[S_PRESSURE_FF] = p_ff
    s[S_PRESSURE] += _coefficient(g[G_PRESSURE_CUTOFF], dt) * (pressure_gauge - s[S_PRESSURE])
    volume_rate = -dv_dl * moment_arm * omega_d
    p_dot = s[S_PRESSURE_FF_RATE] + g[G_PRESSURE] * (p_d - s[S_PRESSURE])
    p_abs = s[S_PRESSURE] + model[ix.P_ATM]
    raw = command_for_mass_flow(_mass_flow(p_dot, s[S_PRESSURE], volume, volume_rate, model), p_abs, model)
    u_ff = command_for_mass_flow(
        _mass_flow(s[S_PRESSURE_FF_RATE], s[S_PRESSURE], volume, volume_rate, model), p_abs, model
    )
    s[S_OUTPUT] += _coefficient(g[G_OUTPUT_CUTOFF], dt) * (raw - s[S_OUTPUT])
    u = min(max(s[S_OUTPUT], -COMMAND_LIMIT_V), COMMAND_LIMIT_V)
    # integrate unless the valve is already full open the way the error pushes (anti-windup)
    if not (abs(raw) >= COMMAND_LIMIT_V and raw * error > 0.0):
        w = 2.0 * math.pi * g[G_BANDWIDTH]
        inertia = max(total_inertia(m, model), g[G_INERTIA_FLOOR])
        s[S_TORQUE_INTEGRAL] += inertia * w * w * 2.0 * math.pi * g[G_INTEGRAL] * error * dt
        # on e + e_dot / w_n, not e alone: the e_dot part damps the estimate's own loop, which at 0 kg (a
        # small inertia for a gravity regressor) would otherwise ring
        sliding = error + error_rate / w
        s[S_PAYLOAD_DELTA] += g[G_ADAPTATION] * sliding * math.sin(theta_d) * dt
        s[S_PAYLOAD_DELTA] = min(max(s[S_PAYLOAD_DELTA], -payload_kg), PAYLOAD_CEILING_KG - payload_kg)
    terms[0] = u
    terms[1] = u_ff
    terms[2] = u - u_ff
    terms[3] = 0.0
    terms[4] = 0.0
    terms[5] = 0.0
    terms[6] = p_d
    return u


@njit(cache=True)
def _prime(
    g: Borrowed,
    s: Borrowed,
    model: Borrowed,
    u_previous: float,
    theta_d: float,
    omega_d: float,
    alpha_d: float,
    pressure_gauge: float,
    payload_kg: float,
    error: float,
    error_rate: float,
) -> None:
    """Set the filters and the torque integral so that this tick's raw command asks for the flow
    u_previous gives: the pressure it needs is the measured one plus what that flow changes, the torque
    integral whatever makes the outer loop ask for it. The payload estimate is kept."""
    m = _payload(payload_kg, s)
    s[S_EXTENDING] = extension_weight(omega_d, model)
    s[S_FRICTION] = friction_torque(omega_d, model)
    extending = s[S_EXTENDING]
    tau_ff, tau_pd = _outer(g, model, theta_d, s[S_FRICTION], alpha_d, error, error_rate, m)
    dl, moment_arm = joint_geometry(theta_d, model)
    ideal, bracket, elastic, volume, dv_dl = muscle_state(dl, model)
    p_ff = _pressure(tau_ff, extending, moment_arm, (ideal, bracket, elastic), model)
    p_abs = pressure_gauge + model[ix.P_ATM]
    inflow, outflow = valve_flows(u_previous, p_abs, model)
    mdot = inflow - outflow
    alpha = model[ix.ALPHA_IN] if mdot > 0.0 else model[ix.ALPHA_OUT]
    volume_rate = -dv_dl * moment_arm * omega_d
    p_dot = (
        mdot * model[ix.GAS_R] * model[ix.TEMPERATURE] * alpha - model[ix.ALPHA_VOLUME] * p_abs * volume_rate
    ) / volume
    p_needed = pressure_gauge + p_dot / g[G_PRESSURE]
    supply = model[ix.P_SUPPLY_ABS] - model[ix.P_ATM]
    p_needed = min(max(p_needed, 0.0), supply)
    tau_needed = group_torque(p_needed, extending, moment_arm, ideal, bracket, elastic, model)
    s[S_TORQUE_INTEGRAL] = tau_needed - tau_pd
    s[S_PRESSURE_FF] = p_ff
    s[S_PRESSURE_FF_RATE] = 0.0
    s[S_PRESSURE] = pressure_gauge
    s[S_OUTPUT] = u_previous
    s[S_TOLD] = payload_kg
    s[S_REF] = theta_d
    s[S_REF_RATE] = omega_d
    s[S_GAP_RATE] = 0.0
    s[S_CASCADE_PRIMED] = 1.0


def align(
    g: np.ndarray,
    s: np.ndarray,
    model: np.ndarray,
    u_previous: float,
    reference: tuple[float, float, float],
    measurement: tuple[float, float, float],
    error_rate: float = 0.0,
) -> None:
    """Bumpless start mid-run (see _prime); measurement is (theta, gauge pressure, told payload)."""
    theta_d, omega_d, alpha_d = reference
    theta, pressure_gauge, payload_kg = measurement
    _prime(g, s, model, u_previous, theta_d, omega_d, alpha_d, pressure_gauge, payload_kg, theta_d - theta, error_rate)
