"""Elbow: tendon-crank joint geometry (docs/model.md §4), gravity and friction, eq 8.

theta = 0 is the forearm hanging straight down; theta grows on flexion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from pamcore import layout as ix
from pamcore.params import bounded, check_bounds


@dataclass(frozen=True, kw_only=True)
class ArmParams:
    arm_mass_kg: float = bounded(7.0, "kg", 0.1, 100.0, "moving link mass")
    link_length_m: float = bounded(0.50, "m", 0.05, 3.0, "joint to payload")
    com_distance_m: float = bounded(0.25, "m", 0.0, 3.0, "joint to link centre of mass")
    link_inertia_kgm2: float = bounded(7.0 * 0.5**2 / 3.0, "kg m^2", 1e-3, 100.0, "I_z about the joint axis")
    crank_radius_m: float = bounded(0.050, "m", 0.005, 0.5, "tendon anchor to pivot")
    crank_offset_deg: float = bounded(10.0, "deg", -90.0, 90.0, "crank angle ahead of the forearm axis")
    guide_forward_m: float = bounded(0.040, "m", -0.5, 0.5, "tendon guide, in front of the pivot")
    guide_up_m: float = bounded(0.080, "m", 0.0, 1.0, "tendon guide, above the pivot")
    viscous_nms: float = bounded(20.0, "N m s/rad", 0.0, 500.0, "viscous damping b")
    coulomb_nm: float = bounded(2.0, "N m", 0.0, 100.0, "Coulomb friction tau_c")
    coulomb_rate_rad_s: float = bounded(0.01, "rad/s", 1e-4, 1.0, "tanh smoothing of Coulomb friction")
    stop_low_deg: float = bounded(0.0, "deg", -10.0, 20.0, "lower hard stop")
    stop_high_deg: float = bounded(110.0, "deg", 90.0, 130.0, "upper hard stop")
    stop_stiffness_nm_rad: float = bounded(2.0e4, "N m/rad", 1e2, 1e6, "stop contact stiffness")
    stop_damping_nms: float = bounded(200.0, "N m s/rad", 0.0, 1e4, "stop contact damping")
    gravity: float = bounded(9.81, "m/s^2", 0.0, 20.0, "gravitational acceleration")

    def __post_init__(self) -> None:
        check_bounds(self)

    def pack_into(self, p: np.ndarray) -> None:
        p[ix.M_ARM] = self.arm_mass_kg
        p[ix.L_ARM] = self.link_length_m
        p[ix.L_COM] = self.com_distance_m
        p[ix.I_Z] = self.link_inertia_kgm2
        p[ix.CRANK_A] = self.crank_radius_m
        p[ix.CRANK_BETA] = math.radians(self.crank_offset_deg)
        p[ix.GUIDE_E] = self.guide_forward_m
        p[ix.GUIDE_H] = self.guide_up_m
        p[ix.VISCOUS_B] = self.viscous_nms
        p[ix.COULOMB_TAU] = self.coulomb_nm
        p[ix.COULOMB_RATE] = self.coulomb_rate_rad_s
        p[ix.STOP_LOW] = math.radians(self.stop_low_deg)
        p[ix.STOP_HIGH] = math.radians(self.stop_high_deg)
        p[ix.STOP_K] = self.stop_stiffness_nm_rad
        p[ix.STOP_C] = self.stop_damping_nms
        p[ix.GRAVITY] = self.gravity
        p[ix.TENDON_L0] = tendon_length(0.0, p)
        p[ix.INV_COULOMB_RATE] = 1.0 / self.coulomb_rate_rad_s
        p[ix.SIN_BETA] = math.sin(p[ix.CRANK_BETA])
        p[ix.COS_BETA] = math.cos(p[ix.CRANK_BETA])


# |offset| below which rotate() is exact to double precision: the first Taylor terms it drops are
# below 1e-19 of the result there; a Runge-Kutta stage is about 1e-3 rad from its step's start
ROTATION_LIMIT_RAD = 0.02


@njit(cache=True, error_model="numpy")
def crank_direction(theta: float, p: np.ndarray) -> tuple[float, float]:
    """sin and cos of theta + beta: the direction of the crank anchor."""
    beta = p[ix.CRANK_BETA]
    return math.sin(theta + beta), math.cos(theta + beta)


@njit(cache=True, error_model="numpy")
def rotate(s: float, c: float, offset: float) -> tuple[float, float]:
    """sin and cos of (x + offset) from s = sin x and c = cos x, by the angle-sum identity with sin and
    cos of a small offset as Taylor polynomials: the plant's step needs the crank direction at four
    nearby angles, and one libm sincos and three of these cost a third of four sincos."""
    # Estrin's scheme in d2 and d4 rather than Horner's: the plant's Runge-Kutta stages wait on this, and
    # pairing the terms halves the chain of dependent multiplications
    d2 = offset * offset
    d4 = d2 * d2
    sin_d = offset * ((1.0 - d2 * (1.0 / 6.0)) + d4 * ((1.0 / 120.0) - d2 * (1.0 / 5040.0)))
    cos_d = (1.0 - d2 * 0.5) + d4 * (((1.0 / 24.0) - d2 * (1.0 / 720.0)) + d4 * (1.0 / 40320.0))
    return s * cos_d + c * sin_d, c * cos_d - s * sin_d


@njit(cache=True, error_model="numpy")
def crank_direction_near(theta: float, theta0: float, s0: float, c0: float, p: np.ndarray) -> tuple[float, float]:
    """crank_direction(theta) from crank_direction(theta0) = (s0, c0), theta near theta0."""
    offset = theta - theta0
    if abs(offset) < ROTATION_LIMIT_RAD:
        return rotate(s0, c0, offset)
    return crank_direction(theta, p)


@njit(cache=True, error_model="numpy")
def tendon_from_direction(s: float, c: float, p: np.ndarray) -> tuple[float, float]:
    """The tendon from the anchor to the guide G as (dx, dy), for the anchor's direction (s, c)."""
    a = p[ix.CRANK_A]
    return p[ix.GUIDE_E] - a * s, p[ix.GUIDE_H] + a * c


@njit(cache=True, error_model="numpy")
def tendon_vector(theta: float, p: np.ndarray) -> tuple[float, float, float, float]:
    """The crank geometry of docs/model.md §4, written once: the tendon from the anchor A(theta) to the
    guide G as (dx, dy), and the anchor's direction (sin, cos of theta + beta)."""
    s, c = crank_direction(theta, p)
    dx, dy = tendon_from_direction(s, c, p)
    return dx, dy, s, c


@njit(cache=True, error_model="numpy")
def tendon_length(theta: float, p: np.ndarray) -> float:
    """Distance from the crank anchor A(theta) to the guide G [m]."""
    dx, dy, _, _ = tendon_vector(theta, p)
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True, error_model="numpy")
def joint_geometry(theta: float, p: np.ndarray) -> tuple[float, float]:
    """(muscle contraction dL [m], tendon moment arm r_perp = -dl/dtheta [m]) at joint angle theta."""
    s, c = crank_direction(theta, p)
    dl, moment_arm, _ = kinematics_from_direction(s, c, p)
    return dl, moment_arm


@njit(cache=True, error_model="numpy")
def kinematics_from_direction(s: float, c: float, p: np.ndarray) -> tuple[float, float, float]:
    """(dL [m], r_perp [m], sin(theta)) for the crank direction (s, c) = sin, cos of theta + beta; the
    angle-sum identity gives sin(theta) to round-off, without a sine of its own."""
    dx, dy = tendon_from_direction(s, c, p)
    a = p[ix.CRANK_A]
    length = math.sqrt(dx * dx + dy * dy)
    moment_arm = (dx * a * c + dy * a * s) / length
    return p[ix.TENDON_L0] - length, moment_arm, s * p[ix.COS_BETA] - c * p[ix.SIN_BETA]


@njit(cache=True, error_model="numpy")
def tendon_angle(theta: float, p: np.ndarray) -> float:
    """theta_f [rad]: the tendon's angle to the upper link (the paper's tau = F r_eff cos(theta_f) n)."""
    dx, dy, _, _ = tendon_vector(theta, p)
    return math.atan2(abs(dx), dy)


@njit(cache=True, error_model="numpy")
def total_inertia(payload_kg: float, p: np.ndarray) -> float:
    """I_z + m_pld l_arm^2 [kg m^2] (eq 8)."""
    return p[ix.I_Z] + payload_kg * p[ix.L_ARM] ** 2


@njit(cache=True, error_model="numpy")
def gravity_torque(theta: float, payload_kg: float, p: np.ndarray) -> float:
    return gravity_torque_at(math.sin(theta), payload_kg, p)


@njit(cache=True, error_model="numpy")
def gravity_torque_at(sin_theta: float, payload_kg: float, p: np.ndarray) -> float:
    return (p[ix.M_ARM] * p[ix.L_COM] + payload_kg * p[ix.L_ARM]) * p[ix.GRAVITY] * sin_theta


@njit(cache=True, error_model="numpy")
def payload_for_gravity_torque(torque: float, sin_theta: float, p: np.ndarray) -> float:
    """Inverse of gravity_torque_at in the payload: the tip payload [kg] whose gravity torque (with the
    arm's own) at sin_theta is torque; sin_theta must be positive."""
    return (torque / (p[ix.GRAVITY] * sin_theta) - p[ix.M_ARM] * p[ix.L_COM]) / p[ix.L_ARM]


@njit(cache=True, error_model="numpy")
def tanh_by_exp(x: float) -> float:
    """tanh(x) as 2 / (1 + e^(-2x)) - 1: one exp, a third of the cost of libm's tanh (an expm1) in the
    plant's step, and exact to ~1e-16 absolute (not relative near 0), all a smoothed sign needs. Saturates
    to +-1 without overflow trouble (e^(-2x) = inf gives -1)."""
    return 2.0 / (1.0 + math.exp(-2.0 * x)) - 1.0


@njit(cache=True, error_model="numpy")
def friction_torque(omega: float, p: np.ndarray) -> float:
    return p[ix.VISCOUS_B] * omega + p[ix.COULOMB_TAU] * tanh_by_exp(omega * p[ix.INV_COULOMB_RATE])


@njit(cache=True, error_model="numpy")
def stop_torque(theta: float, omega: float, p: np.ndarray) -> float:
    """Contact torque of the hard stops: a stiff one-sided spring-damper that can only push back."""
    if theta < p[ix.STOP_LOW]:
        return max(p[ix.STOP_K] * (p[ix.STOP_LOW] - theta) - p[ix.STOP_C] * omega, 0.0)
    if theta > p[ix.STOP_HIGH]:
        return min(p[ix.STOP_K] * (p[ix.STOP_HIGH] - theta) - p[ix.STOP_C] * omega, 0.0)
    return 0.0


@njit(cache=True, error_model="numpy")
def required_torque(theta: float, omega: float, alpha: float, payload_kg: float, p: np.ndarray) -> float:
    """Inverse dynamics, eq 8 plus the model's friction: muscle torque that produces this motion [N m]."""
    return total_inertia(payload_kg, p) * alpha + gravity_torque(theta, payload_kg, p) + friction_torque(omega, p)
