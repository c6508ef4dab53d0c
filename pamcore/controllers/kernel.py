"""Compiled update of every controller kind: one source for the simulator and the control loop.

A controller is (kind, gain vector, state vector). The gain and state slots are named below; the
typed gain dataclasses in pamcore.controllers.gains write the gain vector.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pamcore import layout as ix
from pamcore.arm import joint_geometry, required_torque
from pamcore.controllers import cascade
from pamcore.muscle import muscle_state
from pamcore.plant import pressure_for_group_torque
from pamcore.pointer import Borrowed, data_pointer
from pamcore.valve import COMMAND_LIMIT_V, command_for_mass_flow

# kinds
PID = 0
FUZZY = 1
FEEDFORWARD = 2
FEEDFORWARD_PID = 3
FEEDFORWARD_FUZZY = 4
CASCADE = 5  # beyond the paper: pamcore/controllers/cascade.py

# gain vector slots
G_KP = 0
G_KI = 1
G_KD = 2
G_INTEGRAL_LIMIT = 3  # volts; inf leaves the integral unbounded (the paper's PID)
G_DERIVATIVE_ON_MEASUREMENT = 4
G_G1 = 5
G_G2 = 6
G_H = 7
G_KM = 8
G_OUTPUT_CUTOFF = 9  # Hz, feedback output low-pass
G_RATE_CUTOFF = 10  # Hz, error-rate low-pass
G_DEFUZZIFICATION = 11  # 0: sum of clipped areas (Passino & Yurkovich), 1: max-union centroid
G_SIZE = cascade.G_END  # the cascade's slots follow

# state vector slots
S_INTEGRAL = 0  # volts
S_OUTPUT = 1  # filtered feedback output, volts
S_ERROR_RATE = 2
S_MEASUREMENT_RATE = 3
S_PREVIOUS_ERROR = 4
S_PREVIOUS_ANGLE = 5
S_PRIMED = 6
S_SIZE = cascade.S_END  # the cascade's slots follow from 8

# terms written for telemetry
T_U = 0
T_FEEDFORWARD = 1
T_FEEDBACK = 2
T_P = 3
T_I = 4
T_D = 5
T_PRESSURE_DESIRED = 6  # gauge Pa
T_ERROR_RATE = 7
T_SIZE = 8

if (cascade.G_OUTPUT_CUTOFF, cascade.G_RATE_CUTOFF, cascade.S_OUTPUT) != (G_OUTPUT_CUTOFF, G_RATE_CUTOFF, S_OUTPUT):
    raise ImportError("pamcore.controllers.cascade shares slots the kernel has moved")

DEFUZZ_SUM_OF_AREAS = 0
DEFUZZ_MAX_UNION = 1

# Table 1, verbatim: RULES[rate][error], linguistic index 0..6 = NB..PB
RULES = np.array(
    [
        [6, 6, 5, 4, 3, 3, 2],
        [6, 5, 5, 4, 3, 2, 1],
        [6, 5, 4, 3, 2, 1, 0],
        [6, 5, 4, 3, 2, 1, 0],
        [6, 5, 4, 3, 2, 1, 0],
        [5, 4, 3, 2, 1, 1, 0],
        [4, 3, 3, 2, 1, 0, 0],
    ],
    dtype=np.int64,
)
MF_HALF_WIDTH = 1.0 / 3.0
MF_PER_UNIT = 3.0  # 1 / MF_HALF_WIDTH: half-widths per unit of the normalised universe
# docs/model.md §7: the output universe (not printed in the paper) is the input one scaled by 2.5, centres
# and widths alike, so the defuzzified output spans +-2.5 before h multiplies it. With +-1 the
# controller could never command more than h volts (a tenth of the valve's opening) and the paper's
# Fig 5 optimum (g1 0.45, h 0.65) cannot appear. One constant, for fuzzy and ff+fuzzy alike.
FUZZY_OUTPUT_SPAN = 2.5
UNION_GRID_POINTS = 2401


@njit(cache=True)
def uses_feedforward(kind: int) -> bool:
    return kind == FEEDFORWARD or kind == FEEDFORWARD_PID or kind == FEEDFORWARD_FUZZY


@njit(cache=True)
def uses_pid(kind: int) -> bool:
    return kind == PID or kind == FEEDFORWARD_PID


@njit(cache=True)
def uses_fuzzy(kind: int) -> bool:
    return kind == FUZZY or kind == FEEDFORWARD_FUZZY


@njit(cache=True)
def low_pass_coefficient(cutoff_hz: float, dt: float) -> float:
    if cutoff_hz <= 0.0:
        return 1.0
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt / (tau + dt)


@njit(cache=True)
def active_sets(x: float) -> tuple[int, float, float]:
    """The two neighbouring membership functions a normalised input activates: (left index, mu_l, mu_r).

    Seven triangles centred at -1, -2/3, ..., 1; the outer ones saturate beyond +-1.
    """
    x = min(max(x, -1.0), 1.0)
    pos = (x + 1.0) * MF_PER_UNIT
    left = min(int(math.floor(pos)), 5)
    frac = pos - left
    return left, 1.0 - frac, frac


@njit(cache=True)
def output_centre(index: int) -> float:
    """Centre of output set `index` (0..6 = NB..PB) on the +-FUZZY_OUTPUT_SPAN universe."""
    return FUZZY_OUTPUT_SPAN * (-1.0 + index * MF_HALF_WIDTH)


@njit(cache=True)
def fuzzy_inference(e_norm: float, rate_norm: float, method: int) -> float:
    """Centre of gravity of Table 1 fired with min premises (eq 10): inputs on the normalised universe
    (+-1), output on +-FUZZY_OUTPUT_SPAN."""
    if method == DEFUZZ_MAX_UNION:
        return max_union_centroid(output_strengths(e_norm, rate_norm))
    ie, me_l, me_r = active_sets(e_norm)
    ir, mr_l, mr_r = active_sets(rate_norm)
    numerator = 0.0
    denominator = 0.0
    for a in range(2):
        mu_e = me_l if a == 0 else me_r
        for b in range(2):
            w = min(mu_e, mr_l if b == 0 else mr_r)
            if w > 0.0:
                area = w * (2.0 - w)  # an output triangle clipped at w, up to a common factor (equal widths)
                numerator += area * output_centre(RULES[ir + b, ie + a])
                denominator += area
    return numerator / denominator if denominator > 0.0 else 0.0


@njit(cache=True)
def output_strengths(e_norm: float, rate_norm: float) -> np.ndarray:
    """Firing strength of each output set: the max over the rules that conclude it (max union)."""
    ie, me_l, me_r = active_sets(e_norm)
    ir, mr_l, mr_r = active_sets(rate_norm)
    weights = np.zeros(7)
    for a in range(2):
        mu_e = me_l if a == 0 else me_r
        for b in range(2):
            w = min(mu_e, mr_l if b == 0 else mr_r)
            out = RULES[ir + b, ie + a]
            weights[out] = max(weights[out], w)
    return weights


@njit(cache=True)
def max_union_centroid(weights: np.ndarray) -> float:
    """Centroid of max_k min(w_k, mu_k(y)) over the output universe (+-4/3 of the span), by the trapezoid rule."""
    half_width = FUZZY_OUTPUT_SPAN * MF_HALF_WIDTH
    lo = -FUZZY_OUTPUT_SPAN - half_width
    step = 2.0 * (FUZZY_OUTPUT_SPAN + half_width) / (UNION_GRID_POINTS - 1)
    num = 0.0
    den = 0.0
    for k in range(UNION_GRID_POINTS):
        y = lo + k * step
        mu = 0.0
        for j in range(7):
            if weights[j] > 0.0:
                tri = 1.0 - abs(y - output_centre(j)) / half_width
                mu = max(mu, min(weights[j], tri))
        end = 0.5 if k == 0 or k == UNION_GRID_POINTS - 1 else 1.0
        num += end * mu * y
        den += end * mu
    return num / den if den > 0.0 else 0.0


@njit(cache=True)
def feedforward(
    k_m: float,
    model: np.ndarray,
    theta_d: float,
    omega_d: float,
    alpha_d: float,
    pressure_gauge: float,
    payload_kg: float,
) -> tuple[float, float]:
    """Fig 4a: desired motion -> torque -> force -> desired pressure -> mass flow -> valve voltage.

    Returns (u [V], desired gauge pressure [Pa]).
    """
    torque = required_torque(theta_d, omega_d, alpha_d, payload_kg, model)
    dl, moment_arm = joint_geometry(theta_d, model)
    ideal, bracket, elastic, volume, dv_dl = muscle_state(dl, model)
    # eq 12 on the branch of the motion's sign (eq 7 while lowering), through the whole muscle model the
    # controller was given: its force scale and low-pressure deficit too, so a model that differs from
    # the nominal one (robust tuning, a payload estimate) is applied as it is, not in part
    extending = 1.0 if omega_d < 0.0 else 0.0
    p_desired = pressure_for_group_torque(torque, extending, moment_arm, ideal, bracket, elastic, model)
    supply_gauge = model[ix.P_SUPPLY_ABS] - model[ix.P_ATM]
    p_desired = min(max(p_desired, 0.0), supply_gauge)
    p_dot = -k_m * (pressure_gauge - p_desired)
    volume_rate = -dv_dl * moment_arm * omega_d
    p_abs = pressure_gauge + model[ix.P_ATM]
    numerator = p_dot * volume + model[ix.ALPHA_VOLUME] * p_abs * volume_rate
    rt = model[ix.GAS_R] * model[ix.TEMPERATURE]
    # eq 13: the heat ratio of the path the air takes
    mdot = numerator / (rt * (model[ix.ALPHA_IN] if numerator > 0.0 else model[ix.ALPHA_OUT]))
    return command_for_mass_flow(mdot, p_abs, model), p_desired


@njit(cache=True, inline="always")
def update(
    kind: int,
    g: np.ndarray,
    s: np.ndarray,
    model: np.ndarray,
    dt: float,
    theta_d: float,
    omega_d: float,
    alpha_d: float,
    theta: float,
    pressure_gauge: float,
    payload_kg: float,
    terms: np.ndarray,
) -> float:
    """Advance the controller by one tick and return the valve command u [V]; terms are written."""
    # the tick's body takes its vectors as borrowed pointers, so numba counts no references per tick
    g_, s_, model_, terms_ = data_pointer(g), data_pointer(s), data_pointer(model), data_pointer(terms)
    return _update(kind, g_, s_, model_, dt, theta_d, omega_d, alpha_d, theta, pressure_gauge, payload_kg, terms_)


@njit(cache=True, inline="always")
def _update(
    kind: int,
    g: Borrowed,
    s: Borrowed,
    model: Borrowed,
    dt: float,
    theta_d: float,
    omega_d: float,
    alpha_d: float,
    theta: float,
    pressure_gauge: float,
    payload_kg: float,
    terms: Borrowed,
) -> float:
    error = theta_d - theta
    if s[S_PRIMED] == 0.0:
        s[S_PREVIOUS_ERROR] = error
        s[S_PREVIOUS_ANGLE] = theta
        s[S_PRIMED] = 1.0
    # the tick's chain from the measured angle to u is long; reciprocals of what the tick does not change
    # (dt, g1, g2) are worked out beside it, so that the chain multiplies where it would divide
    inv_dt = 1.0 / dt
    rate_gain = low_pass_coefficient(g[G_RATE_CUTOFF], dt)
    s[S_ERROR_RATE] += rate_gain * ((error - s[S_PREVIOUS_ERROR]) * inv_dt - s[S_ERROR_RATE])
    s[S_MEASUREMENT_RATE] += rate_gain * ((theta - s[S_PREVIOUS_ANGLE]) * inv_dt - s[S_MEASUREMENT_RATE])
    s[S_PREVIOUS_ERROR] = error
    s[S_PREVIOUS_ANGLE] = theta

    if kind == CASCADE:
        terms[T_ERROR_RATE] = s[S_ERROR_RATE]
        return cascade.command(
            g, s, model, dt, theta_d, omega_d, alpha_d, pressure_gauge, payload_kg, error, s[S_ERROR_RATE], terms
        )

    u_ff = 0.0
    p_desired = math.nan
    if uses_feedforward(kind):
        u_ff, p_desired = feedforward(g[G_KM], model, theta_d, omega_d, alpha_d, pressure_gauge, payload_kg)

    raw = 0.0
    p_term = 0.0
    d_term = 0.0
    if uses_pid(kind):
        s[S_INTEGRAL] += g[G_KI] * error * dt
        limit = g[G_INTEGRAL_LIMIT]
        s[S_INTEGRAL] = min(max(s[S_INTEGRAL], -limit), limit)
        p_term = g[G_KP] * error
        d_term = -g[G_KD] * s[S_MEASUREMENT_RATE] if g[G_DERIVATIVE_ON_MEASUREMENT] > 0.5 else g[G_KD] * s[S_ERROR_RATE]
        raw = p_term + s[S_INTEGRAL] + d_term
    elif uses_fuzzy(kind):
        # Table 1 maps a positive error to a negative output; u > 0 fills, so the sign flips here only
        inv_g1, inv_g2 = 1.0 / g[G_G1], 1.0 / g[G_G2]
        cog = fuzzy_inference(error * inv_g1, s[S_ERROR_RATE] * inv_g2, int(g[G_DEFUZZIFICATION]))
        raw = -g[G_H] * cog

    if kind != FEEDFORWARD:
        s[S_OUTPUT] += low_pass_coefficient(g[G_OUTPUT_CUTOFF], dt) * (raw - s[S_OUTPUT])
    u_fb = s[S_OUTPUT] if kind != FEEDFORWARD else 0.0
    u = min(max(u_ff + u_fb, -COMMAND_LIMIT_V), COMMAND_LIMIT_V)
    terms[T_U] = u
    terms[T_FEEDFORWARD] = u_ff
    terms[T_FEEDBACK] = u_fb
    terms[T_P] = p_term
    terms[T_I] = s[S_INTEGRAL]
    terms[T_D] = d_term
    terms[T_PRESSURE_DESIRED] = p_desired
    terms[T_ERROR_RATE] = s[S_ERROR_RATE]
    return u
