"""The parameters identification fits (docs/identification.md §2): each a named quantity written into
real PlantParams fields, so that a fitted model is a plant file (pamcore/plant_file.py)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pamcore.params import ParameterError
from pamcore.plant import PlantParams
from pamcore.valve import COMMAND_LIMIT_V


@dataclass(frozen=True)
class Parameter:
    """One identifiable quantity, expressed through real PlantParams fields (or a multiplier on one)."""

    name: str
    unit: str
    doc: str
    bounds: Callable[[PlantParams], tuple[float, float]]
    get: Callable[[PlantParams, PlantParams], float]  # (plant, base) -> value
    put: Callable[[PlantParams, PlantParams, float], PlantParams]  # (plant, base, value) -> plant


def _arm(plant: PlantParams, **changes: float) -> PlantParams:
    return dataclasses.replace(plant, arm=dataclasses.replace(plant.arm, **changes))


def _valve(plant: PlantParams, **changes: Any) -> PlantParams:
    return dataclasses.replace(plant, valve=dataclasses.replace(plant.valve, **changes))


def _muscle(plant: PlantParams, **changes: Any) -> PlantParams:
    return dataclasses.replace(plant, muscle=dataclasses.replace(plant.muscle, **changes))


def _dead_band_table(table: tuple[float, ...], dead_band_v: float) -> tuple[float, ...]:
    """The area table's breakpoints above 0 V moved affinely so that the first opening one (the dead
    band's edge) sits at dead_band_v and the full-open one stays at 5 V."""
    edge = table[1]
    stretch = (COMMAND_LIMIT_V - dead_band_v) / (COMMAND_LIMIT_V - edge)
    return (table[0], *(dead_band_v + (u - edge) * stretch for u in table[1:-1]), table[-1])


def _dead_band(plant: PlantParams) -> float:
    if plant.valve.table_fraction[1] != 0.0:
        raise ParameterError(
            "valve_dead_band_v", "the valve's area table has no dead band (fraction > 0 at its 2nd point)"
        )
    return plant.valve.table_u_v[1]


def _payload_offset(plant: PlantParams, base: PlantParams, offset_kg: float) -> PlantParams:
    """A point mass at the payload's place, folded into the link: gravity and inertia exactly as a payload
    offset_kg heavier (eq 8), so that the model stays PlantParams fields."""
    arm = base.arm
    mass = arm.arm_mass_kg + offset_kg
    moment = arm.arm_mass_kg * arm.com_distance_m + offset_kg * arm.link_length_m
    if mass < 0.1 or moment < 0.0:
        raise ParameterError("payload_offset_kg", f"{offset_kg} kg leaves the link with negative mass or moment")
    # pack() multiplies I_z by inertia_scale: the point mass's m l^2 is not the link's to scale
    inertia = arm.link_inertia_kgm2 + offset_kg * arm.link_length_m**2 / plant.inertia_scale
    return _arm(plant, arm_mass_kg=mass, com_distance_m=moment / mass, link_inertia_kgm2=inertia)


def _held_offset(plant: PlantParams, base: PlantParams) -> float:
    """The payload offset folded into plant relative to base (0 for a plant that carries none)."""
    return (plant.arm.arm_mass_kg - base.arm.arm_mass_kg) if plant.arm.link_length_m == base.arm.link_length_m else 0.0


# in the order they are applied: the payload offset last, as it reads the final inertia scale
PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter(
            "viscous_damping_nms",
            "N m s/rad",
            "viscous damping b as the plant has it (arm.viscous_nms x friction_scale)",
            lambda b: (0.0, 100.0),
            lambda p, b: p.arm.viscous_nms * p.friction_scale,
            lambda p, b, v: _arm(p, viscous_nms=v / p.friction_scale),
        ),
        Parameter(
            "coulomb_friction_nm",
            "N m",
            "Coulomb friction tau_c as the plant has it (arm.coulomb_nm x friction_scale)",
            lambda b: (0.0, 20.0),
            lambda p, b: p.arm.coulomb_nm * p.friction_scale,
            lambda p, b, v: _arm(p, coulomb_nm=v / p.friction_scale),
        ),
        Parameter(
            "muscle_force_scale",
            "-",
            "plant/model ratio of muscle force (muscle_force_scale)",
            lambda b: (0.5, 1.5),
            lambda p, b: p.muscle_force_scale,
            lambda p, b, v: dataclasses.replace(p, muscle_force_scale=v),
        ),
        Parameter(
            "low_pressure_deficit_pa",
            "Pa",
            "force deficit at low pressure (low_pressure_deficit_pa)",
            lambda b: (0.0, 2e5),
            lambda p, b: p.low_pressure_deficit_pa,
            lambda p, b, v: dataclasses.replace(p, low_pressure_deficit_pa=v),
        ),
        Parameter(
            "valve_discharge_scale",
            "-",
            "multiplier on the base's valve.discharge_coefficient (the valve's flow scale)",
            lambda b: (max(0.3, 0.1 / b.valve.discharge_coefficient), min(2.0, 1.0 / b.valve.discharge_coefficient)),
            lambda p, b: p.valve.discharge_coefficient / b.valve.discharge_coefficient,
            lambda p, b, v: _valve(p, discharge_coefficient=b.valve.discharge_coefficient * v),
        ),
        Parameter(
            "valve_dead_band_v",
            "V",
            "|u| below which the valve stays shut: valve.table_u_v[1], the table above it stretched to 5 V",
            lambda b: (0.01, 1.0),
            lambda p, b: _dead_band(p),
            lambda p, b, v: _valve(p, table_u_v=_dead_band_table(p.valve.table_u_v, v)),
        ),
        Parameter(
            "dead_time_s",
            "s",
            "transport delay valve to muscle (valve_delay_s; the simulator rounds it to whole ticks)",
            lambda b: (0.0, 0.03),
            lambda p, b: p.valve_delay_s,
            lambda p, b, v: dataclasses.replace(p, valve_delay_s=v),
        ),
        Parameter(
            "inertia_scale",
            "-",
            "plant/model ratio of the link's I_z (inertia_scale)",
            lambda b: (0.5, 2.0),
            lambda p, b: p.inertia_scale,
            lambda p, b, v: dataclasses.replace(p, inertia_scale=v),
        ),
        Parameter(
            "extension_elastic_scale",
            "-",
            "eq 7 scale on F_L + F_T (muscle.extension_elastic_scale): the hysteresis branch",
            lambda b: (0.0, 2.0),
            lambda p, b: p.muscle.extension_elastic_scale,
            lambda p, b, v: _muscle(p, extension_elastic_scale=v),
        ),
        Parameter(
            "extension_bracket_scale",
            "-",
            "eq 7 scale on the bladder bracket (muscle.extension_bracket_scale): the hysteresis branch",
            lambda b: (0.0, 2.0),
            lambda p, b: p.muscle.extension_bracket_scale,
            lambda p, b, v: _muscle(p, extension_bracket_scale=v),
        ),
        Parameter(
            "hysteresis_travel_m",
            "m",
            "hysteresis memory: contraction from one force branch to the other (hysteresis_travel_m, "
            "docs/model.md §2.4); fit it on a base that has memory, 0 there being the velocity blend",
            lambda b: (0.5e-3, 20e-3),
            lambda p, b: p.hysteresis_travel_m,
            lambda p, b, v: dataclasses.replace(p, hysteresis_travel_m=v),
        ),
        Parameter(
            "payload_offset_kg",
            "kg",
            "a mass at the payload's place the recorded payload misses: folded into arm mass, centre and I_z",
            lambda b: (-2.0, 10.0),
            _held_offset,
            _payload_offset,
        ),
    )
}
DEFAULT_PARAMETERS = (
    "viscous_damping_nms",
    "coulomb_friction_nm",
    "muscle_force_scale",
    "low_pressure_deficit_pa",
    "valve_discharge_scale",
    "valve_dead_band_v",
    "dead_time_s",
    "inertia_scale",
    "payload_offset_kg",
)


def check_parameters(names: Sequence[str]) -> tuple[str, ...]:
    """The names in PARAMETERS order; ParameterError for an unknown one, a repeat, or none."""
    if not names:
        raise ParameterError("parameters", "name at least one parameter")
    for name in names:
        if name not in PARAMETERS:
            raise ParameterError("parameters", f"{name!r} is not one of {sorted(PARAMETERS)}")
    if len(set(names)) != len(names):
        raise ParameterError("parameters", "a parameter is named twice")
    return tuple(n for n in PARAMETERS if n in names)


def check_bounds(
    base: PlantParams, names: Sequence[str], bounds: Mapping[str, tuple[float, float]]
) -> dict[str, tuple[float, float]]:
    """Narrower search ranges, checked: each of a chosen parameter, finite, low < high, inside the
    parameter's own range; ParameterError (field "bounds.NAME") otherwise."""
    out = {}
    for name, pair in bounds.items():
        field_name = f"bounds.{name}"
        if name not in names:
            raise ParameterError(field_name, f"{name!r} is not one of the parameters fitted ({', '.join(names)})")
        low, high = (float(v) for v in pair)
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ParameterError(field_name, "must be finite")
        if not low < high:
            raise ParameterError(field_name, f"low {low:g} is not below high {high:g}")
        own_low, own_high = PARAMETERS[name].bounds(base)
        if low < own_low or high > own_high:
            where = f"[{low:g}, {high:g}] is outside the parameter's range [{own_low:g}, {own_high:g}]"
            raise ParameterError(field_name, where)
        out[name] = (low, high)
    return out


def plant_for(base: PlantParams, values: Mapping[str, float]) -> PlantParams:
    """base with each named parameter set (in PARAMETERS order)."""
    plant = base
    for name, parameter in PARAMETERS.items():
        if name in values:
            plant = parameter.put(plant, base, float(values[name]))
    return plant


def parameter_values(plant: PlantParams, base: PlantParams, names: Sequence[str]) -> dict[str, float]:
    """Each named parameter's value in plant (relative to base where the parameter is)."""
    return {name: float(PARAMETERS[name].get(plant, base)) for name in names}
