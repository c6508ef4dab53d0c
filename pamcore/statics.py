"""Static figures of a parameter set: holding pressure, torque, payload limit, fill time constant."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcore import layout as ix
from pamcore.arm import gravity_torque, joint_geometry, payload_for_gravity_torque, tendon_angle
from pamcore.chamber import pressure_rate
from pamcore.muscle import air_volume, muscle_state, shape
from pamcore.plant import PlantParams, group_torque, pressure_for_group_torque
from pamcore.valve import valve_flows


@dataclass(frozen=True)
class HoldingPoint:
    angle_rad: float
    payload_kg: float
    torque_nm: float
    moment_arm_m: float
    tendon_angle_rad: float
    contraction_m: float
    contraction_ratio: float
    muscle_radius_m: float
    hold_pressure_gauge_pa: float
    max_payload_kg: float


def hold_pressure(params: PlantParams, theta: float, payload_kg: float, extending: float = 0.0) -> float:
    """Gauge pressure [Pa] at which the muscles balance gravity at theta: on the contraction branch
    (extending = 0, docs/model.md §6's figures), or with the branches blended as the plant does at rest (0.5).

    The same inverse of the whole muscle model that the feedforward applies (force scale and deficit included).
    """
    p = params.pack()
    dl, moment_arm = joint_geometry(theta, p)
    ideal, bracket, elastic, _, _ = muscle_state(dl, p)
    torque = gravity_torque(theta, payload_kg, p)
    return float(pressure_for_group_torque(torque, extending, moment_arm, ideal, bracket, elastic, p))


def max_payload(params: PlantParams, theta: float) -> float:
    """Largest tip payload [kg] held at theta with the supply pressure in the muscles."""
    p = params.pack()
    dl, moment_arm = joint_geometry(theta, p)
    ideal, bracket, elastic, _, _ = muscle_state(dl, p)
    supply_gauge = p[ix.P_SUPPLY_ABS] - p[ix.P_ATM]
    torque = group_torque(supply_gauge, 0.0, moment_arm, ideal, bracket, elastic, p)
    sin_theta = math.sin(theta)
    if sin_theta <= 1e-9:
        return math.inf
    return max(float(payload_for_gravity_torque(torque, sin_theta, p)), 0.0)


def holding_point(params: PlantParams, theta: float, payload_kg: float) -> HoldingPoint:
    p = params.pack()
    dl, moment_arm = joint_geometry(theta, p)
    _, radius, _ = shape(dl, p)
    return HoldingPoint(
        angle_rad=theta,
        payload_kg=payload_kg,
        torque_nm=float(gravity_torque(theta, payload_kg, p)),
        moment_arm_m=float(moment_arm),
        tendon_angle_rad=float(tendon_angle(theta, p)),
        contraction_m=float(dl),
        contraction_ratio=float(dl / p[ix.L0]),
        muscle_radius_m=float(radius),
        hold_pressure_gauge_pa=hold_pressure(params, theta, payload_kg),
        max_payload_kg=max_payload(params, theta),
    )


def fill_time(
    params: PlantParams,
    theta: float,
    u: float,
    p_start_gauge: float,
    p_end_gauge: float,
    fraction: float = 0.632,
) -> float:
    """Time [s] for the pressure to cover `fraction` of a step from p_start to p_end, joint held fixed.

    Eq 3 with dV/dt = 0, integrated by scipy. u > 0 fills towards supply, u < 0 vents to atmosphere.
    """
    # here, not at the top: the closed loop (and so the control process) imports this module's statics
    from scipy.integrate import solve_ivp

    p = params.pack()
    dl, _ = joint_geometry(theta, p)
    inv_volume = 1.0 / air_volume(dl, p)
    target = p_start_gauge + fraction * (p_end_gauge - p_start_gauge) + p[ix.P_ATM]

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        inflow, outflow = valve_flows(u, y[0], p)
        return [float(pressure_rate(y[0], inflow, outflow, inv_volume, 0.0, p))]  # the joint held: dV/dt = 0

    def reached(_t: float, y: np.ndarray) -> float:
        return float(y[0] - target)

    reached.terminal = True  # type: ignore[attr-defined]
    sol = solve_ivp(rhs, (0.0, 60.0), [p_start_gauge + p[ix.P_ATM]], events=reached, rtol=1e-9, atol=1e-3)
    if not sol.t_events[0].size:
        return math.inf
    return float(sol.t_events[0][0])
