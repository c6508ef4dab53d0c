"""A fit's plan and its starts: what every start needs, checked once, and one start solved on its own, so
that the starts can run anywhere (in turn here, or spread over the tuning cluster's workers by
app/services/model_fit.py) and give the same answer (docs/identification.md §2, "Fit")."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from pamcore.identify.parameters import DEFAULT_PARAMETERS, check_bounds, check_parameters, parameter_values
from pamcore.identify.problem import Fit, Problem, solve
from pamcore.identify.runs import NUISANCE, RecordedRun, sigmas
from pamcore.params import ParameterError
from pamcore.plant import PlantParams

START_SPREAD = 0.25  # starts after the first: the base moved up to this fraction of each range either side


@dataclass(frozen=True)
class Plan:
    """A checked fit: the problem's ingredients and each start's initial vector (the first is the base)."""

    base: PlantParams
    names: tuple[str, ...]
    runs: tuple[RecordedRun, ...]
    bounds: Mapping[str, tuple[float, float]]
    sigma_angle: float
    sigma_pressure: float
    candidates: tuple[np.ndarray, ...]
    max_nfev: int

    @property
    def starts(self) -> int:
        return len(self.candidates)

    def problem(self, sigma_angle: float | None = None, sigma_pressure: float | None = None) -> Problem:
        return Problem(
            self.base,
            self.names,
            self.runs,
            self.sigma_angle if sigma_angle is None else sigma_angle,
            self.sigma_pressure if sigma_pressure is None else sigma_pressure,
            bounds=self.bounds,
        )


@dataclass(frozen=True)
class StartFit:
    fit: Fit
    evaluations: int  # replays this start took


def make_plan(
    runs: Sequence[RecordedRun],
    base: PlantParams,
    parameters: Sequence[str] | None = None,
    *,
    starts: int = 3,
    seed: int = 0,
    max_nfev: int = 40,
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> Plan:
    """The plan of a fit (identify's arguments); ParameterError for an unknown parameter, bounds crossed
    or outside the parameter's range, no runs, or fewer than one start."""
    if not runs:
        raise ParameterError("runs", "name at least one recorded run to fit")
    if starts < 1:
        raise ParameterError("starts", "must be at least 1")
    names = check_parameters(list(parameters) if parameters is not None else list(DEFAULT_PARAMETERS))
    searched = check_bounds(base, names, bounds or {})
    sigma_a, sigma_p = sigmas(base)
    problem = Problem(base, names, runs, sigma_a, sigma_p, bounds=searched)
    z_base = np.concatenate((problem.scaled(parameter_values(base, base, names)), np.zeros(NUISANCE * len(runs))))
    if np.any(z_base[: len(names)] < 0.0) or np.any(z_base[: len(names)] > 1.0):
        bad = names[int(np.argmax((z_base[: len(names)] < 0) | (z_base[: len(names)] > 1)))]
        raise ParameterError(bad, "the base's value is outside the range identification searches")
    rng = np.random.default_rng(seed)
    candidates = [z_base]
    for _ in range(starts - 1):
        z = z_base.copy()
        z[: len(names)] = np.clip(z_base[: len(names)] + rng.uniform(-START_SPREAD, START_SPREAD, len(names)), 0.0, 1.0)
        candidates.append(z)
    return Plan(base, names, tuple(runs), searched, sigma_a, sigma_p, tuple(candidates), max_nfev)


def solve_start(plan: Plan, k: int) -> StartFit:
    """Start k of the plan, solved on a problem of its own (nothing shared between starts)."""
    problem = plan.problem()
    fit = solve(problem, plan.candidates[k], plan.max_nfev)
    return StartFit(fit, problem.evaluations)


def local_starts(plan: Plan) -> list[StartFit]:
    """Every start of the plan, in turn, here."""
    return [solve_start(plan, k) for k in range(plan.starts)]


def best_start(fits: Sequence[StartFit]) -> StartFit:
    """The start of lowest cost (the first of equals, whatever order the starts ended in elsewhere)."""
    return min(fits, key=lambda f: f.fit.cost)
