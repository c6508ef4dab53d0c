"""A plant as data: a preset plus named overrides of its PlantParams fields (docs/identification.md).

The overrides are a mapping of PlantParams field names, with nested mappings for `valve`, `muscle` and
`arm`, e.g. ``{"friction_scale": 1.3, "valve": {"discharge_coefficient": 0.7}}``. Reading the file is
the caller's business (pamcore does no I/O); here the mapping is checked and applied.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from pamcore.params import ParameterError
from pamcore.plant import PlantParams

NESTED = ("valve", "muscle", "arm")


def _number(path: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(path, f"must be a number, got {type(value).__name__}")
    if not math.isfinite(value) and value != math.inf:
        raise ParameterError(path, "must be finite")
    return float(value)


def _value(path: str, field: dataclasses.Field[Any], value: Any) -> Any:
    """The override as the field's type: a number, a whole number (muscle count, hysteresis elements), or a
    tuple of numbers (the valve's area table); its bounds are the dataclass's own check."""
    default = field.default
    if isinstance(default, tuple):
        if not isinstance(value, list | tuple):
            raise ParameterError(path, f"must be a list of numbers, got {type(value).__name__}")
        numbers = tuple(_number(f"{path}[{k}]", v) for k, v in enumerate(value))
        if not all(math.isfinite(v) for v in numbers):
            raise ParameterError(path, "must be finite")
        return numbers
    if isinstance(default, int) and not isinstance(default, bool):  # muscle count, hysteresis elements
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(path, f"must be a whole number, got {value!r}")
        return value
    return _number(path, value)


def _apply(instance: Any, overrides: Mapping[str, Any], prefix: str) -> Any:
    if not isinstance(overrides, Mapping):
        raise ParameterError(prefix.rstrip(".") or "plant", f"must be an object, got {type(overrides).__name__}")
    fields = {f.name: f for f in dataclasses.fields(instance)}
    changes: dict[str, Any] = {}
    for name, value in overrides.items():
        path = f"{prefix}{name}"
        if not isinstance(name, str) or name not in fields:
            known = ", ".join(sorted(fields))
            raise ParameterError(path, f"is not a parameter here; known: {known}")
        if prefix == "" and name in NESTED:
            changes[name] = _apply(getattr(instance, name), value, f"{name}.")
        else:
            changes[name] = _value(path, fields[name], value)
    try:
        return dataclasses.replace(instance, **changes)
    except ParameterError as exc:
        if prefix and not exc.field.startswith(prefix):
            raise ParameterError(f"{prefix}{exc.field}", exc.reason) from None
        raise


def plant_with_overrides(base: PlantParams, overrides: Mapping[str, Any]) -> PlantParams:
    """`base` with the overrides applied; ParameterError (field path, reason) for an unknown name, a value
    of the wrong type, or one out of bounds. The base is unchanged (the dataclasses are frozen)."""
    result: PlantParams = _apply(base, overrides, "")
    return result


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def overrides_of(plant: PlantParams, base: PlantParams) -> dict[str, Any]:
    """The inverse: the smallest overrides that make `base` into `plant`
    (plant_with_overrides(base, overrides_of(plant, base)) == plant)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(plant):
        mine, theirs = getattr(plant, f.name), getattr(base, f.name)
        if f.name in NESTED:
            nested = {
                g.name: _plain(getattr(mine, g.name))
                for g in dataclasses.fields(mine)
                if getattr(mine, g.name) != getattr(theirs, g.name)
            }
            if nested:
                out[f.name] = nested
        elif mine != theirs:
            out[f.name] = _plain(mine)
    return out
