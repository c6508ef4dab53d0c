"""identify(): the multi-start fit, the reweighting and polish, and the identifiability loop that puts
back what the runs cannot tell (docs/identification.md §2)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcore.identify.parameters import (
    PARAMETERS,
    check_parameters,
    parameter_values,
    plant_for,
)
from pamcore.identify.problem import UNIDENTIFIABLE_SPAN, Problem, covariance, signal_blocks, simultaneous_z, solve
from pamcore.identify.runs import NUISANCE, RecordedRun, rms_errors
from pamcore.identify.starts import Plan, StartFit, best_start, local_starts, make_plan
from pamcore.params import ParameterError
from pamcore.plant import PlantParams
from pamcore.plant_file import overrides_of


@dataclass(frozen=True)
class Identification:
    base: PlantParams
    plant: PlantParams  # base with the identified parameters (the others at base)
    parameters: dict[str, float]  # every chosen parameter: fitted, or the base value where not identifiable
    intervals: dict[str, tuple[float, float] | None]  # 95 %; None where not identifiable
    identifiable: dict[str, bool]
    fit: dict[str, float | None]
    starts: int
    evaluations: int  # replays of the training runs (a Jacobian column is one)
    cost: float  # 0.5 sum of squared weighted residuals at the optimum

    @property
    def overrides(self) -> dict[str, Any]:
        """The model as a plant file's overrides on the base (pamcore.plant_file)."""
        return overrides_of(self.plant, self.base)

    def as_dict(self) -> dict[str, Any]:
        return {
            "parameters": self.parameters,
            "intervals": {k: (list(v) if v is not None else None) for k, v in self.intervals.items()},
            "identifiable": self.identifiable,
            "fit": self.fit,
            "overrides": self.overrides,
            "starts": self.starts,
            "evaluations": self.evaluations,
        }


def identify(
    runs: Sequence[RecordedRun],
    holdout: Sequence[RecordedRun],
    base: PlantParams,
    parameters: Sequence[str] | None = None,
    *,
    starts: int = 3,
    seed: int = 0,
    max_nfev: int = 40,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    run_starts: Callable[[Plan], Sequence[StartFit]] = local_starts,
) -> Identification:
    """Fit the named parameters (default DEFAULT_PARAMETERS) of base to runs; score on holdout.

    `starts`: the base itself and starts - 1 points drawn around it (a quarter of each range either
    side, seeded). `bounds`: a narrower [low, high] searched for some of the parameters (check_bounds).
    `run_starts` solves the plan's starts (in turn here by default; app/services/model_fit.py spreads
    them over the cluster's workers): the answer does not depend on where they ran.
    ParameterError for an unknown parameter, bounds crossed or outside the parameter's range, or no runs.
    """
    plan = make_plan(runs, base, parameters, starts=starts, seed=seed, max_nfev=max_nfev, bounds=bounds)
    return finish(plan, run_starts(plan), holdout)


def finish(plan: Plan, fits: Sequence[StartFit], holdout: Sequence[RecordedRun]) -> Identification:
    """From the plan's solved starts: the best, reweighted and polished, what the runs cannot tell put
    back to the base and the rest refitted, the intervals, and the scores on holdout."""
    if len(fits) != plan.starts:
        raise ParameterError("starts", f"{len(fits)} starts solved of the plan's {plan.starts}")
    base, names, runs, searched, max_nfev = plan.base, plan.names, plan.runs, plan.bounds, plan.max_nfev
    best = best_start(fits).fit

    # reweight each channel by its own residual spread, so that neither angle nor pressure dominates
    # by a wrong guess of the sensors' noise, and polish from the best start
    half = [2 * run.t.size for run in runs]
    angle_rows = np.concatenate(
        [np.arange(h // 2) + off for h, off in zip(half, np.cumsum([0, *half[:-1]]), strict=True)]
    )
    mask = np.zeros(best.residuals.size, dtype=bool)
    mask[angle_rows] = True
    problem = plan.problem(
        plan.sigma_angle * float(np.sqrt(np.mean(best.residuals[mask] ** 2))),
        plan.sigma_pressure * float(np.sqrt(np.mean(best.residuals[~mask] ** 2))),
    )
    problem.evaluations = sum(f.evaluations for f in fits)
    best = solve(problem, best.z, max_nfev)

    active = list(names)
    fixed: dict[str, float] = {}
    evaluations = 0
    for _ in range(len(names)):
        cov, null = covariance(best, len(active), signal_blocks(runs))
        half_width = simultaneous_z(len(active)) * np.sqrt(np.maximum(np.diag(cov), 0.0))  # in units of each range
        lost = [n for k, n in enumerate(active) if null[k] > 0.1 or half_width[k] > UNIDENTIFIABLE_SPAN]
        if not lost:
            break
        for n in lost:
            fixed[n] = PARAMETERS[n].get(base, base)
        keep = [k for k, n in enumerate(active) if n not in lost]
        active = [active[k] for k in keep]
        if not active:
            break
        values = problem.values(best.z)
        evaluations += problem.evaluations
        problem = Problem(base, tuple(active), runs, problem.sigma_angle, problem.sigma_pressure, bounds=searched)
        z0 = np.concatenate((problem.scaled({n: values[n] for n in active}), best.z[len(names) :]))
        names = tuple(active)
        best = solve(problem, z0, max_nfev)

    values = problem.values(best.z) if active else {}
    plant = plant_for(base, {**fixed, **values})
    intervals: dict[str, tuple[float, float] | None] = {n: None for n in fixed}
    if active:
        cov, _ = covariance(best, len(active), signal_blocks(runs))
        z = simultaneous_z(len(active))
        for k, n in enumerate(active):
            w = z * math.sqrt(max(float(cov[k, k]), 0.0)) * float(problem.span[k])
            intervals[n] = (values[n] - w, values[n] + w)
    chosen = check_parameters([*fixed, *active])
    fitted = parameter_values(plant, base, chosen)
    nuisance = best.z[len(active) :]
    train_a, train_p = rms_errors(plant, runs, [nuisance[NUISANCE * r : NUISANCE * (r + 1)] for r in range(len(runs))])
    fit: dict[str, float | None] = {
        "train_angle_rms_deg": train_a,
        "train_pressure_rms_kpa": train_p,
        "holdout_angle_rms_deg": None,
        "holdout_pressure_rms_kpa": None,
        "base_holdout_angle_rms_deg": None,
        "base_holdout_pressure_rms_kpa": None,
    }
    if holdout:
        fit["holdout_angle_rms_deg"], fit["holdout_pressure_rms_kpa"] = rms_errors(plant, holdout)
        fit["base_holdout_angle_rms_deg"], fit["base_holdout_pressure_rms_kpa"] = rms_errors(base, holdout)
    return Identification(
        base=base,
        plant=plant,
        parameters=fitted,
        intervals={n: intervals[n] for n in chosen},
        identifiable={n: n in active for n in chosen},
        fit=fit,
        starts=plan.starts,
        evaluations=evaluations + problem.evaluations,
        cost=best.cost,
    )
