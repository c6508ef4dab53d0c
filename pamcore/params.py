"""Bounded, unit-carrying fields for the frozen parameter dataclasses."""

from __future__ import annotations

import dataclasses
import math
from typing import Any


def bounded(default: float, unit: str, low: float, high: float, doc: str = "", *, off_at_inf: bool = False) -> Any:
    """A dataclass field with its unit and inclusive bounds kept in the metadata.

    `off_at_inf`: +inf is allowed and means the feature is off (a limit that does not limit).
    """
    return dataclasses.field(
        default=default,
        metadata={"unit": unit, "bounds": (low, high), "doc": doc, "off_at_inf": off_at_inf},
    )


class ParameterError(ValueError):
    """A parameter is non-finite or outside its bounds."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


def check_bounds(instance: Any) -> None:
    """Raise ParameterError for the first field that is non-finite or out of bounds."""
    for f in dataclasses.fields(instance):
        bounds = f.metadata.get("bounds")
        if bounds is None:
            continue
        value = getattr(instance, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParameterError(f.name, f"must be a number, got {type(value).__name__}")
        if not math.isfinite(value) and not (f.metadata["off_at_inf"] and value == math.inf):
            raise ParameterError(f.name, "must be finite")
        low, high = bounds
        if value != math.inf and not low <= value <= high:
            raise ParameterError(f.name, f"{value} is outside [{low}, {high}] {f.metadata['unit']}")


def describe(cls: type) -> dict[str, dict[str, Any]]:
    """Unit, bounds and default of each bounded field of a parameter dataclass."""
    out: dict[str, dict[str, Any]] = {}
    for f in dataclasses.fields(cls):
        if "bounds" in f.metadata:
            out[f.name] = {
                "unit": f.metadata["unit"],
                "min": f.metadata["bounds"][0],
                "max": f.metadata["bounds"][1],
                "default": f.default,
                "doc": f.metadata["doc"],
                "off_at_inf": f.metadata["off_at_inf"],
            }
    return out
