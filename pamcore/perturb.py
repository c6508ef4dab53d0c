"""Seeded Monte Carlo draws of the plant for robust tuning: the parameters the paper could not pin down
(muscle force, friction, inertia, the low-pressure force deficit), each uniform within a stated range."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcore.params import ParameterError
from pamcore.plant import PlantParams

# the PlantParams fields a draw may change, in the order of the draw's columns
PERTURBED = ("muscle_force_scale", "friction_scale", "inertia_scale", "low_pressure_deficit_pa")


@dataclass(frozen=True, kw_only=True)
class PerturbationRanges:
    """Inclusive ranges [low, high] of each perturbed plant parameter; a range of one value keeps it fixed.

    Defaults: +-10 % force, friction 0.8-1.4x, inertia 0.9-1.2x, deficit 0-150 kPa (paper-sim to rig-like).
    Each range must lie inside the parameter's own bounds (PlantParams)."""

    muscle_force_scale: tuple[float, float] = (0.85, 1.05)
    friction_scale: tuple[float, float] = (0.8, 1.4)
    inertia_scale: tuple[float, float] = (0.9, 1.2)
    low_pressure_deficit_pa: tuple[float, float] = (0.0, 150e3)

    def __post_init__(self) -> None:
        fields = {f.name: f for f in dataclasses.fields(PlantParams)}
        for name in PERTURBED:
            low, high = getattr(self, name)
            if not (np.isfinite(low) and np.isfinite(high)) or low > high:
                raise ParameterError(name, f"range [{low}, {high}] must be finite with low <= high")
            lo_b, hi_b = fields[name].metadata["bounds"]
            if low < lo_b or high > hi_b:
                raise ParameterError(name, f"range [{low}, {high}] is outside the parameter's bounds [{lo_b}, {hi_b}]")


def draw_values(ranges: PerturbationRanges, count: int, seed: int) -> np.ndarray:
    """(count, len(PERTURBED)) values, uniform in each range; draw i depends on (seed, i) alone, so a
    larger study extends a smaller one with the same seed."""
    out = np.empty((count, len(PERTURBED)))
    for i in range(count):
        u = np.random.default_rng([seed, i]).random(len(PERTURBED))
        for j, name in enumerate(PERTURBED):
            low, high = getattr(ranges, name)
            out[i, j] = low + u[j] * (high - low)
    return out


def perturbed_plants(base: PlantParams, values: np.ndarray) -> list[PlantParams]:
    """The base plant with each row of draw_values written into the perturbed fields."""
    changes: list[dict[str, Any]] = [dict(zip(PERTURBED, map(float, row), strict=True)) for row in values]
    return [dataclasses.replace(base, **c) for c in changes]
