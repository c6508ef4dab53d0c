"""Proportional servo valve: orifice mass flow (eq 1-2), voltage-to-area table and eq 14.

Pressures here are absolute. The command `u` is the offset from the closed centre in volts:
u > 0 opens the supply-to-muscle path, u < 0 the muscle-to-exhaust path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pamcore import layout as ix
from pamcore.params import ParameterError, bounded, check_bounds

# docs/model.md §5: |u| breakpoints [V] and open area as a fraction of A_max (fill and vent alike)
DEFAULT_TABLE_U = (0.0, 0.10, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)
DEFAULT_TABLE_FRACTION = (0.0, 0.0, 0.02, 0.07, 0.17, 0.27, 0.37, 0.48, 0.59, 0.70, 0.81, 0.92, 1.0)
COMMAND_LIMIT_V = 5.0


@dataclass(frozen=True, kw_only=True)
class ValveParams:
    supply_gauge_pa: float = bounded(0.83e6, "Pa", 1e5, 1.5e6, "supply pressure, gauge")
    atmosphere_pa: float = bounded(101_325.0, "Pa", 5e4, 1.2e5, "ambient (exhaust) pressure")
    gas_constant: float = bounded(287.05, "J/(kg K)", 200.0, 400.0, "specific gas constant of air")
    temperature_k: float = bounded(293.15, "K", 200.0, 400.0, "air temperature (isothermal supply)")
    gamma: float = bounded(1.4, "-", 1.01, 1.67, "ratio of specific heats")
    discharge_coefficient: float = bounded(0.8, "-", 0.1, 1.0, "C_d of the orifice")
    max_area_m2: float = bounded(14.54e-6, "m^2", 1e-7, 1e-3, "fully open geometric area")
    leak_fraction: float = bounded(0.0, "-", 0.0, 0.05, "leak area at closed centre, fraction of A_max")
    table_u_v: tuple[float, ...] = DEFAULT_TABLE_U
    table_fraction: tuple[float, ...] = DEFAULT_TABLE_FRACTION

    def __post_init__(self) -> None:
        check_bounds(self)
        u = np.asarray(self.table_u_v, dtype=float)
        f = np.asarray(self.table_fraction, dtype=float)
        if u.shape != f.shape or not 2 <= u.size <= ix.TABLE_MAX:
            raise ParameterError("table_u_v", f"needs 2..{ix.TABLE_MAX} points, as many as table_fraction")
        if not (np.all(np.isfinite(u)) and np.all(np.isfinite(f))):
            raise ParameterError("table_u_v", "must be finite")
        if u[0] != 0.0 or u[-1] != COMMAND_LIMIT_V or np.any(np.diff(u) <= 0):
            raise ParameterError("table_u_v", "must rise strictly from 0 to 5 V")
        if f[0] != 0.0 or f[-1] != 1.0 or np.any(np.diff(f) < 0):
            raise ParameterError("table_fraction", "must rise from 0 to 1")

    @property
    def supply_abs_pa(self) -> float:
        return self.supply_gauge_pa + self.atmosphere_pa

    def pack_into(self, p: np.ndarray) -> None:
        p[ix.P_ATM] = self.atmosphere_pa
        p[ix.P_SUPPLY_ABS] = self.supply_abs_pa
        p[ix.GAS_R] = self.gas_constant
        p[ix.TEMPERATURE] = self.temperature_k
        p[ix.GAMMA] = self.gamma
        p[ix.CD] = self.discharge_coefficient
        p[ix.A_MAX] = self.max_area_m2
        p[ix.LEAK_FRACTION] = self.leak_fraction
        n = len(self.table_u_v)
        p[ix.TABLE_COUNT] = n
        p[ix.TABLE_START : ix.TABLE_START + n] = self.table_u_v
        p[ix.TABLE_START + ix.TABLE_MAX : ix.TABLE_START + ix.TABLE_MAX + n] = self.table_fraction
        p[ix.GAS_ROOT] = math.sqrt(2.0 / (self.gas_constant * self.temperature_k))
        p[ix.GAS_CRITICAL] = critical_ratio(self.gamma)
        p[ix.GAS_CHOKED] = choked_coefficient(self.gamma)
        p[ix.INV_GAMMA] = 1.0 / self.gamma
        p[ix.GAMMA_FACTOR] = self.gamma / (self.gamma - 1.0)


@njit(cache=True, error_model="numpy")
def critical_ratio(gamma: float) -> float:
    return (2.0 / (gamma + 1.0)) ** (gamma / (gamma - 1.0))


@njit(cache=True, error_model="numpy")
def choked_coefficient(gamma: float) -> float:
    """C2 of eq 2."""
    return (2.0 / (gamma + 1.0)) ** (1.0 / (gamma - 1.0)) * math.sqrt(gamma / (gamma + 1.0))


@njit(cache=True, error_model="numpy")
def subsonic_coefficient(ratio: float, gamma: float) -> float:
    """C1 of eq 2 with the corrected exponent (gamma+1)/gamma."""
    return _subsonic(ratio, 1.0 / gamma, gamma / (gamma - 1.0))


@njit(cache=True, error_model="numpy")
def _subsonic(ratio: float, inv_gamma: float, gamma_factor: float) -> float:
    """subsonic_coefficient with 1/gamma and gamma/(gamma-1) given."""
    root = ratio**inv_gamma  # r^(2/g) - r^((g+1)/g) = root^2 - ratio * root
    return math.sqrt(max(gamma_factor * (root * root - ratio * root), 0.0))


@njit(cache=True, error_model="numpy")
def flow_coefficient(ratio: float, gamma: float) -> float:
    """C of eq 1 (corrected): choked below the critical ratio, subsonic above."""
    if ratio <= critical_ratio(gamma):
        return choked_coefficient(gamma)
    return subsonic_coefficient(ratio, gamma)


@njit(cache=True, error_model="numpy")
def orifice_mass_flow(cd_area: float, p_from: float, p_to: float, gas_r: float, temp: float, gamma: float) -> float:
    """Signed mass flow [kg/s] from `p_from` to `p_to` (absolute pressures) through C_d*A."""
    if p_from >= p_to:
        if p_from <= 0.0:
            return 0.0
        return cd_area * p_from * math.sqrt(2.0 / (gas_r * temp)) * flow_coefficient(p_to / p_from, gamma)
    return -orifice_mass_flow(cd_area, p_to, p_from, gas_r, temp, gamma)


@njit(cache=True, error_model="numpy", inline="always")
def _orifice_flow(cd_area: float, p_from: float, p_to: float, p: np.ndarray) -> float:
    """orifice_mass_flow with sqrt(2/RT), the critical ratio, C2, 1/gamma and gamma/(gamma-1) read from
    the packed vector (worked out once, when packing). Not recursive, so that it inlines."""
    upstream, downstream, sign = (p_from, p_to, 1.0) if p_from >= p_to else (p_to, p_from, -1.0)
    if upstream <= 0.0:
        return 0.0
    ratio = downstream / upstream
    if ratio <= p[ix.GAS_CRITICAL]:
        coefficient = p[ix.GAS_CHOKED]
    else:
        coefficient = _subsonic(ratio, p[ix.INV_GAMMA], p[ix.GAMMA_FACTOR])
    return sign * (cd_area * upstream * p[ix.GAS_ROOT] * coefficient)


@njit(cache=True, error_model="numpy")
def area_fraction(u_abs: float, p: np.ndarray) -> float:
    """Open area of one path as a fraction of A_max, for a command magnitude |u| [V] (linear in the table)."""
    n = int(p[ix.TABLE_COUNT])
    f0 = ix.TABLE_START + ix.TABLE_MAX
    if u_abs >= p[ix.TABLE_START + n - 1]:
        return p[f0 + n - 1]
    for k in range(1, n):
        u_hi = p[ix.TABLE_START + k]
        if u_abs < u_hi:
            u_lo = p[ix.TABLE_START + k - 1]
            return p[f0 + k - 1] + (u_abs - u_lo) / (u_hi - u_lo) * (p[f0 + k] - p[f0 + k - 1])
    return p[f0 + n - 1]


@njit(cache=True, error_model="numpy")
def command_for_fraction(fraction: float, p: np.ndarray) -> float:
    """Inverse of the table: the smallest |u| [V] that opens `fraction` of A_max.

    Any positive fraction maps past the dead band, so a commanded flow is never swallowed by it.
    """
    n = int(p[ix.TABLE_COUNT])
    # indexed, not sliced: the controller's tick passes its model as a borrowed pointer (pamcore.pointer)
    u0 = ix.TABLE_START
    f0 = ix.TABLE_START + ix.TABLE_MAX
    if fraction <= 0.0:
        return 0.0
    if fraction >= 1.0:
        return p[u0 + n - 1]
    for k in range(1, n):
        f_hi, f_lo = p[f0 + k], p[f0 + k - 1]
        if f_hi >= fraction and f_hi > f_lo:
            return p[u0 + k - 1] + (fraction - f_lo) / (f_hi - f_lo) * (p[u0 + k] - p[u0 + k - 1])
    return p[u0 + n - 1]


@njit(cache=True, error_model="numpy")
def valve_openings(u: float, p: np.ndarray) -> tuple[float, float]:
    """C_d * A of the fill and of the vent path [m^2] for command u [V] (leak included)."""
    u = min(max(u, -COMMAND_LIMIT_V), COMMAND_LIMIT_V)
    leak = p[ix.LEAK_FRACTION]
    fill_fraction = leak + (area_fraction(u, p) if u > 0.0 else 0.0)
    vent_fraction = leak + (area_fraction(-u, p) if u < 0.0 else 0.0)
    cda = p[ix.CD] * p[ix.A_MAX]
    return cda * fill_fraction, cda * vent_fraction


@njit(cache=True, error_model="numpy", inline="always")
def flows_through(fill_cda: float, vent_cda: float, p_muscle_abs: float, p: np.ndarray) -> tuple[float, float]:
    """Mass flows (into, out of the muscles) [kg/s], each >= 0, through given openings (valve_openings)."""
    fill = 0.0
    vent = 0.0
    if fill_cda > 0.0:
        fill = _orifice_flow(fill_cda, p[ix.P_SUPPLY_ABS], p_muscle_abs, p)
    if vent_cda > 0.0:
        vent = _orifice_flow(vent_cda, p_muscle_abs, p[ix.P_ATM], p)
    inflow = max(fill, 0.0) + max(-vent, 0.0)
    outflow = max(vent, 0.0) + max(-fill, 0.0)
    return inflow, outflow


@njit(cache=True, error_model="numpy")
def valve_flows(u: float, p_muscle_abs: float, p: np.ndarray) -> tuple[float, float]:
    """Mass flows (into the muscles, out of the muscles) [kg/s], each >= 0, for command u [V]."""
    fill_cda, vent_cda = valve_openings(u, p)
    return flows_through(fill_cda, vent_cda, p_muscle_abs, p)


@njit(cache=True, error_model="numpy")
def command_for_mass_flow(mdot: float, p_muscle_abs: float, p: np.ndarray) -> float:
    """Eq 14 (with the sqrt(2/RT) factor restored) and the inverse table: u [V] for a desired flow."""
    r, temp, gamma = p[ix.GAS_R], p[ix.TEMPERATURE], p[ix.GAMMA]
    if mdot == 0.0:
        return 0.0
    if mdot > 0.0:
        p_up, p_down, sign = p[ix.P_SUPPLY_ABS], p_muscle_abs, 1.0
    else:
        p_up, p_down, sign = p_muscle_abs, p[ix.P_ATM], -1.0
    if p_up <= p_down:
        return 0.0  # no pressure drop to drive the flow: opening the path would reverse it
    c = flow_coefficient(p_down / p_up, gamma)
    area = abs(mdot) / (p[ix.CD] * p_up * math.sqrt(2.0 / (r * temp)) * c)
    return sign * command_for_fraction(area / p[ix.A_MAX], p)
