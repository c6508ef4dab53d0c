"""The coupled plant: arm dynamics (eq 8) driven by the muscle group, pressure dynamics (eq 3).

State x = (theta [rad], omega [rad/s], muscle pressure [Pa absolute]). The valve command reaching
the orifice is held constant over a step (zero-order hold); its transport delay and the sensors
live in the simulator, which owns time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from pamcore import hysteresis
from pamcore import layout as ix
from pamcore.arm import (
    ArmParams,
    crank_direction,
    crank_direction_near,
    friction_torque,
    gravity_torque_at,
    joint_geometry,
    kinematics_from_direction,
    stop_torque,
    total_inertia,
)
from pamcore.chamber import pressure_rate
from pamcore.muscle import MuscleParams, blended_force, muscle_state, pressure_from_terms
from pamcore.params import ParameterError, bounded, check_bounds
from pamcore.pointer import data_pointer
from pamcore.valve import ValveParams, flows_through, valve_openings

LOW_PRESSURE_THRESHOLD_PA = 0.275e6  # the paper's "model is poor below 40 psi"
MIN_TRAVEL_M = 1e-6  # a shorter travel between the branches than this is a switch, which the blend already is


@dataclass(frozen=True, kw_only=True)
class PlantParams:
    """One complete parameter set: the simulated plant, or the controller's internal model of it."""

    valve: ValveParams = field(default_factory=ValveParams)
    muscle: MuscleParams = field(default_factory=MuscleParams)
    arm: ArmParams = field(default_factory=ArmParams)
    alpha_in: float = bounded(1.4, "-", 1.0, 1.67, "eq 3 heat ratio of inflow")
    alpha_out: float = bounded(1.0, "-", 1.0, 1.67, "eq 3 heat ratio of outflow")
    alpha_volume: float = bounded(1.2, "-", 1.0, 1.67, "eq 3 heat ratio of volume change")
    muscle_force_scale: float = bounded(1.0, "-", 0.5, 1.5, "plant/model ratio of muscle force")
    friction_scale: float = bounded(1.0, "-", 0.5, 2.0, "plant/model ratio of b and tau_c")
    inertia_scale: float = bounded(1.0, "-", 0.5, 2.0, "plant/model ratio of I_z")
    low_pressure_deficit_pa: float = bounded(0.0, "Pa", 0.0, 2e5, "p_lo of the low-pressure force deficit")
    low_pressure_threshold_pa: float = bounded(LOW_PRESSURE_THRESHOLD_PA, "Pa", 1e4, 1e6, "deficit ends here")
    hysteresis_rate_rad_s: float = bounded(0.02, "rad/s", 1e-4, 1.0, "blend of eq 4 into eq 7 by velocity")
    hysteresis_travel_m: float = bounded(
        0.0, "m", 0.0, 0.05, "memory model: contraction from one branch to the other (0: off, the velocity blend)"
    )
    hysteresis_elements: int = bounded(
        4, "-", 1, hysteresis.MAX_ELEMENTS, "memory model: Maxwell-slip elements (a whole number)"
    )
    valve_delay_s: float = bounded(0.006, "s", 0.0, 0.1, "transport delay valve to muscle")
    angle_quantum_deg: float = bounded(0.15, "deg", 0.0, 5.0, "angle sensor resolution")
    angle_noise_deg: float = bounded(0.1, "deg", 0.0, 5.0, "angle sensor noise, 1 sigma")
    pressure_noise_pa: float = bounded(2000.0, "Pa", 0.0, 1e5, "pressure sensor noise, 1 sigma")

    def __post_init__(self) -> None:
        check_bounds(self)
        elements = self.hysteresis_elements
        if isinstance(elements, bool) or not isinstance(elements, int):
            raise ParameterError("hysteresis_elements", f"must be a whole number, got {elements!r}")
        if 0.0 < self.hysteresis_travel_m < MIN_TRAVEL_M:
            raise ParameterError("hysteresis_travel_m", f"must be 0 (off) or at least {MIN_TRAVEL_M} m")

    @property
    def has_memory(self) -> bool:
        """Whether the muscles' hysteresis has memory (docs/model.md §2.4) rather than the velocity blend."""
        return self.hysteresis_travel_m > 0.0

    def pack(self) -> np.ndarray:
        """The flat vector the compiled kernels read (see pamcore.layout)."""
        p = np.zeros(ix.SIZE)
        self.valve.pack_into(p)
        self.muscle.pack_into(p)
        self.arm.pack_into(p)
        p[ix.ALPHA_IN] = self.alpha_in
        p[ix.ALPHA_OUT] = self.alpha_out
        p[ix.ALPHA_VOLUME] = self.alpha_volume
        p[ix.FORCE_SCALE] = self.muscle_force_scale
        p[ix.P_LOW_DEFICIT] = self.low_pressure_deficit_pa
        p[ix.P_LOW_THRESHOLD] = self.low_pressure_threshold_pa
        p[ix.HYSTERESIS_RATE] = self.hysteresis_rate_rad_s
        p[ix.INV_P_LOW_THRESHOLD] = 1.0 / self.low_pressure_threshold_pa
        p[ix.INV_HYSTERESIS_RATE] = 1.0 / self.hysteresis_rate_rad_s
        p[ix.HYST_ELEMENTS] = self.hysteresis_elements
        p[ix.HYST_TRAVEL] = self.hysteresis_travel_m
        p[ix.I_Z] *= self.inertia_scale
        p[ix.VISCOUS_B] *= self.friction_scale
        p[ix.COULOMB_TAU] *= self.friction_scale
        return p

    @property
    def delay_steps_at_1ms(self) -> int:
        return round(self.valve_delay_s / 1e-3)


def nominal_model() -> PlantParams:
    """The controller's internal model: docs/model.md §2 as tabulated."""
    return PlantParams()


def default_plant() -> PlantParams:
    """The default simulated plant: the model with the deliberate mismatch of docs/model.md §2.1 (`paper-sim`)."""
    return replace(
        nominal_model(),
        muscle_force_scale=0.95,
        friction_scale=1.10,
        inertia_scale=1.05,
        low_pressure_deficit_pa=90e3,
    )


def rig_like_plant() -> PlantParams:
    """`paper-sim` with the larger low-pressure force deficit the paper blames for its experimental
    differences (docs/model.md §2.3: p_lo = 150 kPa below the same 0.275 MPa)."""
    return replace(default_plant(), low_pressure_deficit_pa=150e3)


def hysteretic_plant() -> PlantParams:
    """`paper-sim` with muscle hysteresis that has memory (docs/model.md §2.4): 4 Maxwell-slip elements, 4 mm
    of contraction (1 % of L0) from one force branch to the other, so the arm at rest keeps the branch it came on."""
    return replace(default_plant(), hysteresis_travel_m=4e-3, hysteresis_elements=4)


# docs/model.md §2.3: the simulation figures (5-7) run on paper-sim, the experimental ones (10-16) on rig-like
PLANT_PRESETS = {"paper-sim": default_plant, "rig-like": rig_like_plant, "hysteretic": hysteretic_plant}
DEFAULT_PRESET = "paper-sim"


def plant_preset(name: str) -> PlantParams:
    try:
        return PLANT_PRESETS[name]()
    except KeyError:
        raise KeyError(f"unknown plant {name!r}; choose one of {sorted(PLANT_PRESETS)}") from None


@njit(cache=True, error_model="numpy")
def effective_pressure(p_gauge: float, p: np.ndarray) -> float:
    """Gauge pressure the braid acts with, after the plant's low-pressure deficit (docs/model.md §2.1)."""
    deficit = p[ix.P_LOW_DEFICIT]
    threshold = p[ix.P_LOW_THRESHOLD]
    if deficit > 0.0 and p_gauge < threshold:
        shortfall = 1.0 - p_gauge * p[ix.INV_P_LOW_THRESHOLD]
        return p_gauge - deficit * shortfall * shortfall
    return p_gauge


@njit(cache=True, error_model="numpy")
def pressure_for_effective(p_effective: float, p: np.ndarray) -> float:
    """Inverse of effective_pressure [Pa gauge], in closed form.

    Below the threshold P_eff = x - d (1 - x/T)^2 is a parabola rising in x; its smaller root, written
    as 2c / (-b + sqrt(b^2 - 4ac)) so that it stays exact as d goes to zero.
    """
    deficit = p[ix.P_LOW_DEFICIT]
    threshold = p[ix.P_LOW_THRESHOLD]
    if deficit <= 0.0 or p_effective >= threshold:
        return p_effective
    a = deficit / (threshold * threshold)
    b = -(2.0 * deficit / threshold + 1.0)
    c = deficit + p_effective
    return 2.0 * c / (-b + math.sqrt(b * b - 4.0 * a * c))


@njit(cache=True, error_model="numpy")
def extension_weight(omega: float, p: np.ndarray) -> float:
    """0 while the muscle shortens (theta rising, eq 4), 1 while it lengthens (eq 7), smooth between."""
    # 0.5 (1 - tanh(omega / rate)), written as the logistic it equals: one exp, no cancellation
    return 1.0 / (1.0 + math.exp(2.0 * omega * p[ix.INV_HYSTERESIS_RATE]))


@njit(cache=True, error_model="numpy")
def group_torque(
    p_gauge: float,
    extending: float,
    moment_arm: float,
    ideal: float,
    bracket: float,
    elastic: float,
    p: np.ndarray,
) -> float:
    """Torque of the muscle group [N m] from its force terms at one contraction: the low-pressure deficit,
    the eq 4/7 blend, the slack clamp, the force scale, tau = n F r_perp. The plant and its inverse use it."""
    force = max(blended_force(effective_pressure(p_gauge, p), ideal, bracket, elastic, extending, p), 0.0)
    return p[ix.N_PAM] * p[ix.FORCE_SCALE] * force * moment_arm


@njit(cache=True, error_model="numpy")
def pressure_for_group_torque(
    torque: float,
    extending: float,
    moment_arm: float,
    ideal: float,
    bracket: float,
    elastic: float,
    p: np.ndarray,
) -> float:
    """Inverse of group_torque (where the tendon is taut) [Pa gauge]: eq 11, eq 12, the deficit undone."""
    force = torque / (p[ix.N_PAM] * p[ix.FORCE_SCALE] * moment_arm)
    return pressure_for_effective(pressure_from_terms(force, ideal, bracket, elastic, extending, p), p)


@njit(cache=True, error_model="numpy")
def joint_torque(theta: float, omega: float, p_gauge: float, p: np.ndarray) -> float:
    """Torque of the muscle group about the joint [N m]."""
    dl, moment_arm = joint_geometry(theta, p)
    ideal, bracket, elastic, _, _ = muscle_state(dl, p)
    return group_torque(p_gauge, extension_weight(omega, p), moment_arm, ideal, bracket, elastic, p)


@njit(cache=True, error_model="numpy", inline="always")
def _derivative(
    theta: float,
    omega: float,
    pressure: float,
    direction: tuple[float, float],
    fill_cda: float,
    vent_cda: float,
    payload_kg: float,
    inv_inertia: float,
    p: np.ndarray,
    held_extending: float,
) -> tuple[float, float, float]:
    """Right-hand side with the crank direction at theta (arm.crank_direction), the valve's openings and
    1 / (I_z + m l^2) of the step already worked out. `held_extending` is the hysteresis memory's weight
    of eq 7 over the step, or negative for the velocity blend."""
    dl, moment_arm, sin_theta = kinematics_from_direction(direction[0], direction[1], p)
    ideal, bracket, elastic, volume, dv_dl = muscle_state(dl, p)
    extending = extension_weight(omega, p) if held_extending < 0.0 else held_extending
    torque = group_torque(pressure - p[ix.P_ATM], extending, moment_arm, ideal, bracket, elastic, p)
    net = (
        torque - gravity_torque_at(sin_theta, payload_kg, p) - friction_torque(omega, p) + stop_torque(theta, omega, p)
    )
    alpha = net * inv_inertia
    # dL/dtheta = -r_perp: the muscle shortens as the joint flexes
    volume_rate = -dv_dl * moment_arm * omega
    inflow, outflow = flows_through(fill_cda, vent_cda, pressure, p)
    return omega, alpha, pressure_rate(pressure, inflow, outflow, 1.0 / volume, volume_rate, p)


@njit(cache=True, error_model="numpy")
def derivative(
    theta: float, omega: float, pressure: float, u: float, payload_kg: float, p: np.ndarray
) -> tuple[float, float, float]:
    """Right-hand side of the plant ODE for a held valve command u [V]."""
    fill_cda, vent_cda = valve_openings(u, p)
    j = 1.0 / total_inertia(payload_kg, p)
    return _derivative(theta, omega, pressure, crank_direction(theta, p), fill_cda, vent_cda, payload_kg, j, p, -1.0)


@njit(cache=True, error_model="numpy", inline="always")
def rk4_step(
    theta: float, omega: float, pressure: float, u: float, payload_kg: float, dt: float, p: np.ndarray
) -> tuple[float, float, float]:
    """One classical Runge-Kutta step of length dt [s] of the plant without hysteresis memory (the velocity
    blend). The command and the payload are held over the step, so the valve's openings (its area table)
    and the inertia are worked out once, not at each of the four stages; the crank direction is one
    sincos, rotated to the other stages' angles."""
    return _rk4(theta, omega, pressure, u, payload_kg, dt, p, -1.0)


@njit(cache=True, error_model="numpy")
def memory_step(
    theta: float,
    omega: float,
    pressure: float,
    u: float,
    payload_kg: float,
    dt: float,
    p: np.ndarray,
    memory: np.ndarray,
) -> tuple[float, float, float]:
    """One step of the plant whatever its hysteresis: rk4_step exactly when the plant has no memory
    (`memory` untouched), else rk4_step with the memory's weight of eq 7 held over the step (as the
    command is), and the memory then moved by the step's contraction (pamcore.hysteresis; all zeros,
    the virgin state, is an arm with no history: the branches' mean, as the blend has it at rest)."""
    travel = p[ix.HYST_TRAVEL]
    if travel <= 0.0:
        return rk4_step(theta, omega, pressure, u, payload_kg, dt, p)
    elements = int(p[ix.HYST_ELEMENTS])
    weight = hysteresis.extension_weight(memory, elements)
    before = joint_geometry(theta, p)[0]
    theta, omega, pressure = _rk4(theta, omega, pressure, u, payload_kg, dt, p, weight)
    hysteresis.move(memory, joint_geometry(theta, p)[0] - before, elements, travel)
    return theta, omega, pressure


@njit(cache=True, error_model="numpy")
def memory_extension_weight(omega: float, p: np.ndarray, memory: np.ndarray) -> float:
    """The weight of eq 7 the plant's force has now: from the memory, or without one from the speed."""
    if p[ix.HYST_TRAVEL] <= 0.0:
        return extension_weight(omega, p)
    return hysteresis.extension_weight(memory, int(p[ix.HYST_ELEMENTS]))


@njit(cache=True, error_model="numpy", inline="always")
def _rk4(
    theta: float,
    omega: float,
    pressure: float,
    u: float,
    payload_kg: float,
    dt: float,
    p: np.ndarray,
    held_extending: float,
) -> tuple[float, float, float]:
    raw = data_pointer(p)  # the step's many inlined calls take it uncounted (pamcore.pointer)
    fo, vo = valve_openings(u, raw)
    m = payload_kg
    j = 1.0 / total_inertia(payload_kg, raw)
    s0, c0 = crank_direction(theta, raw)
    k1 = _derivative(theta, omega, pressure, (s0, c0), fo, vo, m, j, raw, held_extending)
    h = 0.5 * dt
    t2 = theta + h * k1[0]
    d2 = crank_direction_near(t2, theta, s0, c0, raw)
    k2 = _derivative(t2, omega + h * k1[1], pressure + h * k1[2], d2, fo, vo, m, j, raw, held_extending)
    t3 = theta + h * k2[0]
    d3 = crank_direction_near(t3, theta, s0, c0, raw)
    k3 = _derivative(t3, omega + h * k2[1], pressure + h * k2[2], d3, fo, vo, m, j, raw, held_extending)
    t4 = theta + dt * k3[0]
    d4 = crank_direction_near(t4, theta, s0, c0, raw)
    k4 = _derivative(t4, omega + dt * k3[1], pressure + dt * k3[2], d4, fo, vo, m, j, raw, held_extending)
    w = dt / 6.0
    return (
        theta + w * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        omega + w * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        pressure + w * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
    )


@dataclass(frozen=True)
class PlantState:
    theta: float
    omega: float
    pressure_abs: float


class Plant:
    """Python face of the plant equations, for statics, tests and the simulator driver."""

    def __init__(self, params: PlantParams) -> None:
        self.params = params
        self.packed = params.pack()

    def derivative(self, state: PlantState, u: float, payload_kg: float) -> tuple[float, float, float]:
        return derivative(state.theta, state.omega, state.pressure_abs, u, payload_kg, self.packed)

    def step(self, state: PlantState, u: float, payload_kg: float, dt: float) -> PlantState:
        return PlantState(*rk4_step(state.theta, state.omega, state.pressure_abs, u, payload_kg, dt, self.packed))
