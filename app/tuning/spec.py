"""A tuning spec checked against the controller and turned into a plan: the gain sets, payloads and plant
draws whose runs the job evaluates. Everything refused here is refused before anything is queued."""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from app.schemas.tuning import GainAxis, TuningSpec
from app.services.errors import Invalid
from pamcore.controllers.base import Controller
from pamcore.controllers.gains import Gains, with_changes
from pamcore.controllers.registry import controller_class
from pamcore.params import ParameterError
from pamcore.perturb import PERTURBED, PerturbationRanges, draw_values, perturbed_plants
from pamcore.plant import PlantParams, plant_preset
from pamcore.trajectory import Trajectory

MAX_RUNS = 20_000  # runs of one job (gain sets x payloads x plant draws)
MAX_SIMULATED_S = 600_000.0  # simulated seconds of one job
SWITCHES = ("derivative_on_measurement", "max_union")  # 0/1 choices, not tunable ranges
DT = 1e-3


@dataclass(frozen=True)
class Plan:
    spec: TuningSpec
    controller: type[Controller]
    base: Gains  # the controller's defaults with the fixed gains
    axes: dict[str, np.ndarray]  # grid values of each tuned gain (grid and robust)
    candidates: list[dict[str, float]]  # the tuned gains of each candidate (grid and robust)
    plant: PlantParams
    plants: list[PlantParams]  # the base plant, or one per draw (robust)
    draws: np.ndarray | None  # (draws, len(PERTURBED)) for robust
    trajectory: Trajectory
    runs_total: int

    @property
    def payloads(self) -> list[float]:
        return list(self.spec.payloads_kg)

    def gains_of(self, tuned: dict[str, float]) -> Gains:
        return with_changes(self.base, tuned)

    def draw_dict(self, d: int) -> dict[str, float] | None:
        if self.draws is None:
            return None
        return {name: float(v) for name, v in zip(PERTURBED, self.draws[d], strict=True)}


def axis_values(axis: GainAxis) -> np.ndarray:
    if axis.points == 1:
        return np.array([axis.low])
    values = (
        np.geomspace(axis.low, axis.high, axis.points) if axis.log else np.linspace(axis.low, axis.high, axis.points)
    )
    return np.round(values, 10)


def _check_axis(axis: GainAxis, index: int, fields: dict[str, dataclasses.Field[float]], controller: str) -> None:
    where = f"gains.{index}"
    if axis.name not in fields:
        raise Invalid(f"{where}.name", f"{axis.name!r} is not a gain of {controller} (has {sorted(fields)})")
    if axis.name in SWITCHES:
        raise Invalid(f"{where}.name", f"{axis.name} is a 0/1 switch; set it in fixed_gains")
    low, high = fields[axis.name].metadata["bounds"]
    unit = fields[axis.name].metadata["unit"]
    if axis.low < low or axis.high > high:
        raise Invalid(
            where,
            f"{axis.name} range [{axis.low}, {axis.high}] is outside the gain's own bounds [{low}, {high}] {unit}",
        )


def plan(spec: TuningSpec, stored: PlantParams | None = None) -> Plan:
    """Check the spec against the controller and the job limits; raise Invalid naming the field.
    `stored`: the plant of the stored model the spec names (app/services/models.py stored_plant)."""
    cls = controller_class(spec.controller)
    fields = {f.name: f for f in dataclasses.fields(cls.gains_type)}
    for i, axis in enumerate(spec.gains):
        _check_axis(axis, i, fields, spec.controller)
    try:
        base = with_changes(cls.gains_type(), spec.fixed_gains)
    except ParameterError as exc:
        raise Invalid(f"fixed_gains.{exc.field}", exc.reason) from None
    axes = {a.name: axis_values(a) for a in spec.gains}
    candidates: list[dict[str, float]] = []
    if spec.kind != "optuna":
        candidates = [dict(zip(axes, map(float, combo), strict=True)) for combo in itertools.product(*axes.values())]
    payloads = len(spec.payloads_kg)
    draws = spec.draws if spec.kind == "robust" else 1
    # an optuna job runs the base gains first (its J's reference), then every trial
    runs = (spec.trials + 1) * payloads if spec.kind == "optuna" else len(candidates) * payloads * draws
    trajectory = spec.trajectory.to_pamcore()
    if runs > MAX_RUNS:
        raise Invalid("gains", f"the job needs {runs} runs; at most {MAX_RUNS}")
    if runs * trajectory.duration_s > MAX_SIMULATED_S:
        raise Invalid(
            "trajectory", f"{runs} runs of {trajectory.duration_s:g} s exceed {MAX_SIMULATED_S:g} simulated seconds"
        )
    if isinstance(spec.plant, str):
        plant = plant_preset(spec.plant)
    elif stored is None:
        raise Invalid("plant", "a stored model is tuned on in the service, which reads it from its database")
    else:
        plant = stored
    values: np.ndarray | None = None
    plants = [plant]
    if spec.kind == "robust":
        try:
            ranges = PerturbationRanges(**spec.perturbation.model_dump())
        except ParameterError as exc:
            raise Invalid(f"perturbation.{exc.field}", exc.reason) from None
        values = draw_values(ranges, spec.draws, spec.seed)
        plants = perturbed_plants(plant, values)
    for tuned in candidates[:1] + candidates[-1:]:
        try:
            with_changes(base, tuned)
        except ParameterError as exc:  # pragma: no cover - the axes are inside the bounds
            raise Invalid(f"gains.{exc.field}", exc.reason) from None
    if not all(math.isfinite(v) for a in axes.values() for v in a):
        raise Invalid("gains", "non-finite grid value")
    return Plan(spec, cls, base, axes, candidates, plant, plants, values, trajectory, runs)
