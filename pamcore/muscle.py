"""McKibben muscle: braid kinematics, force in contraction (eq 4-6) and extension (eq 7), inverse (eq 12).

Pressures are gauge. Contraction `dl` [m] is the shortening from the resting length L0.
The thickness term uses the dimensionally consistent form of docs/model.md §3 (item 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pamcore import layout as ix
from pamcore.params import bounded, check_bounds


@dataclass(frozen=True, kw_only=True)
class MuscleParams:
    count: int = 4
    rest_length_m: float = bounded(0.40, "m", 0.05, 2.0, "resting active length L0")
    rest_radius_m: float = bounded(0.0127, "m", 0.002, 0.1, "resting braid radius R0")
    rest_thickness_m: float = bounded(0.0016, "m", 1e-4, 0.02, "resting bladder thickness t0")
    rest_braid_angle_deg: float = bounded(25.0, "deg", 5.0, 50.0, "resting braid angle from the axis")
    rubber_modulus_pa: float = bounded(1.5e6, "Pa", 0.0, 1e8, "bladder modulus E_R")
    dead_volume_m3: float = bounded(1.0e-4, "m^3", 0.0, 0.01, "lines, manifold and fittings")
    extension_bracket_scale: float = bounded(0.3, "-", 0.0, 2.0, "eq 7 scale on the bladder bracket")
    extension_elastic_scale: float = bounded(0.8, "-", 0.0, 2.0, "eq 7 scale on F_L + F_T")

    def __post_init__(self) -> None:
        check_bounds(self)
        if isinstance(self.count, bool) or not isinstance(self.count, int) or not 1 <= self.count <= 32:
            from pamcore.params import ParameterError

            raise ParameterError("count", "must be a whole number of muscles from 1 to 32")

    @property
    def braid_length_m(self) -> float:
        return self.rest_length_m / math.cos(math.radians(self.rest_braid_angle_deg))

    @property
    def turns(self) -> float:
        return (
            self.braid_length_m
            * math.sin(math.radians(self.rest_braid_angle_deg))
            / (2.0 * math.pi * self.rest_radius_m)
        )

    @property
    def bladder_volume_m3(self) -> float:
        r0, t0 = self.rest_radius_m, self.rest_thickness_m
        return math.pi * (r0**2 - (r0 - t0) ** 2) * self.rest_length_m

    def pack_into(self, p: np.ndarray) -> None:
        p[ix.N_PAM] = self.count
        p[ix.L0] = self.rest_length_m
        p[ix.R0] = self.rest_radius_m
        p[ix.T0] = self.rest_thickness_m
        p[ix.BRAID_B] = self.braid_length_m
        p[ix.TURNS_N] = self.turns
        p[ix.V_BLADDER] = self.bladder_volume_m3
        p[ix.E_RUBBER] = self.rubber_modulus_pa
        p[ix.V_DEAD] = self.dead_volume_m3
        p[ix.EXT_BRACKET] = self.extension_bracket_scale
        p[ix.EXT_ELASTIC] = self.extension_elastic_scale
        n = self.turns
        p[ix.INV_2PI_N] = 1.0 / (2.0 * math.pi * n)
        p[ix.INV_4PI_N2] = 1.0 / (4.0 * math.pi * n * n)
        p[ix.BLADDER_OVER_PI] = self.bladder_volume_m3 / math.pi
        p[ix.INV_L0] = 1.0 / self.rest_length_m


@njit(cache=True, error_model="numpy")
def shape(dl: float, p: np.ndarray) -> tuple[float, float, float]:
    """Length L, braid radius R and bladder thickness t [m] at contraction dl (braid and bladder conserved)."""
    length = p[ix.L0] - dl
    radius, thickness, _ = _radius_thickness(length, 1.0 / length, p)
    return length, radius, thickness


@njit(cache=True, error_model="numpy")
def _radius_thickness(length: float, inv_length: float, p: np.ndarray) -> tuple[float, float, float]:
    """(R, t, R^2) at muscle length L. R^2 comes from L directly, not by squaring R, so that the square
    roots of R and of the bladder's inner radius run side by side, not one after the other: the plant's
    step waits on this chain at every Runge-Kutta stage."""
    b = p[ix.BRAID_B]
    radius_sq = max(b * b - length * length, 0.0) * p[ix.INV_2PI_N] ** 2
    inner_sq = radius_sq - p[ix.BLADDER_OVER_PI] * inv_length
    radius = math.sqrt(radius_sq)
    return radius, radius - math.sqrt(max(inner_sq, 0.0)), radius_sq


@njit(cache=True, error_model="numpy")
def force_terms(dl: float, p: np.ndarray) -> tuple[float, float, float]:
    """(ideal braid area, bladder bracket, elastic force F_L + F_T): F = P*ideal + P*bracket + elastic."""
    ideal, bracket, elastic, _, _ = muscle_state(dl, p)
    return ideal, bracket, elastic


@njit(cache=True, error_model="numpy")
def muscle_state(dl: float, p: np.ndarray) -> tuple[float, float, float, float, float]:
    """Everything the plant needs of the group at contraction dl, from one evaluation of the shape:
    (ideal area, bladder bracket, elastic force [N], air volume [m^3], dV_air/dL [m^2])."""
    length = p[ix.L0] - dl
    inv_length = 1.0 / length
    radius, thickness, radius_sq = _radius_thickness(length, inv_length, p)
    b, v_b = p[ix.BRAID_B], p[ix.V_BLADDER]
    length_sq = length * length
    ideal = (3.0 * length_sq - b * b) * p[ix.INV_4PI_N2]
    inv_hoop = 2.0 * p[ix.INV_4PI_N2] / radius  # 1 / (2 pi R N^2)
    bracket = v_b * inv_length - thickness * length_sq * inv_hoop
    e_r = p[ix.E_RUBBER]
    f_l = e_r * v_b * (p[ix.INV_L0] - inv_length)
    f_t = e_r * length * (thickness * length - p[ix.T0] * p[ix.L0]) * inv_hoop
    count = p[ix.N_PAM]
    volume = count * (math.pi * radius_sq * length - v_b) + p[ix.V_DEAD]
    # d(pi R^2 L)/dL with R^2 = (B^2 - L^2)/(2 pi N)^2
    dv_dl = count * math.pi * (radius_sq - 2.0 * length_sq * p[ix.INV_2PI_N] ** 2)
    return ideal, bracket, f_l + f_t, volume, dv_dl


@njit(cache=True, error_model="numpy")
def branch_scales(extending: float, p: np.ndarray) -> tuple[float, float]:
    """The contraction/extension blend, written once: the scales on the bladder bracket and on F_L + F_T.

    `extending` 0 is eq 4 (1, 1); 1 is eq 7 (0.3, 0.8 by default); between, a linear blend.
    """
    return 1.0 + extending * (p[ix.EXT_BRACKET] - 1.0), 1.0 + extending * (p[ix.EXT_ELASTIC] - 1.0)


@njit(cache=True, error_model="numpy")
def blended_force(
    p_gauge: float, ideal: float, bracket: float, elastic: float, extending: float, p: np.ndarray
) -> float:
    """Eq 4 blended into eq 7 by `extending` (0..1), before the slack clamp [N]."""
    bracket_scale, elastic_scale = branch_scales(extending, p)
    return p_gauge * (ideal + bracket_scale * bracket) + elastic_scale * elastic


@njit(cache=True, error_model="numpy")
def pressure_from_terms(
    force: float, ideal: float, bracket: float, elastic: float, extending: float, p: np.ndarray
) -> float:
    """Eq 12 (corrected: it divides by the bracket), the exact inverse of blended_force [Pa gauge]."""
    bracket_scale, elastic_scale = branch_scales(extending, p)
    return (force - elastic_scale * elastic) / (ideal + bracket_scale * bracket)


@njit(cache=True, error_model="numpy")
def branch_force(p_gauge: float, dl: float, extending: float, p: np.ndarray) -> float:
    """Force of one muscle [N] before the slack clamp; `extending` blends eq 4 (0) into eq 7 (1)."""
    ideal, bracket, elastic = force_terms(dl, p)
    return blended_force(p_gauge, ideal, bracket, elastic, extending, p)


@njit(cache=True, error_model="numpy")
def muscle_force(p_gauge: float, dl: float, extending: float, p: np.ndarray) -> float:
    """Force of one muscle [N]; a tendon cannot push, so never below zero."""
    return max(branch_force(p_gauge, dl, extending, p), 0.0)


@njit(cache=True, error_model="numpy")
def pressure_for_force(force: float, dl: float, extending: float, p: np.ndarray) -> float:
    """Eq 12 (corrected): gauge pressure [Pa] at which one muscle pulls `force` [N]."""
    ideal, bracket, elastic = force_terms(dl, p)
    return pressure_from_terms(force, ideal, bracket, elastic, extending, p)


@njit(cache=True, error_model="numpy")
def air_volume(dl: float, p: np.ndarray) -> float:
    """Air volume of the muscle group plus dead volume [m^3]."""
    return muscle_state(dl, p)[3]


@njit(cache=True, error_model="numpy")
def air_volume_per_length(dl: float, p: np.ndarray) -> float:
    """dV_air/dL [m^2] of the group (L the muscle length); negative: a shorter muscle holds more air."""
    return muscle_state(dl, p)[4]
