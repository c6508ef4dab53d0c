"""Runs per second of the scored batch kernel alone and of a tuning job around it, measured side by side.

The job figure includes everything a job adds in this process (planning, chunking, collecting, eq 18, the
summary) but no database: the difference between the two is the job machinery's per-run overhead.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from app.schemas.tuning import TuningSpec
from app.tuning import jobs
from app.tuning.spec import plan
from app.tuning.work import LocalExecutor
from pamcore.batch import NU, OMEGA, score_runs
from pamcore.controllers.gains import pack
from pamcore.gain_schedule import GainSchedule
from pamcore.metrics import combined_score


def fig5_spec(side: int = 21) -> TuningSpec:
    """The paper's Fig 5 job: fuzzy alone, 23 kg, g2 0.6, side x side points of g1 x h, 25-s runs."""
    return TuningSpec.model_validate(
        {
            "controller": "fuzzy",
            "gains": [
                {"name": "g1", "low": 0.15, "high": 1.05, "points": side},
                {"name": "h", "low": 0.2, "high": 2.0, "points": side},
            ],
            "fixed_gains": {"g2": 0.6},
            "payloads_kg": [23.0],
            "plant": "paper-sim",
        }
    )


def tuning_figures(runs: int = 100, repeats: int = 3) -> dict[str, Any]:
    side = max(2, math.isqrt(runs))
    checked = plan(fig5_spec(side))
    controller = checked.controller(checked.base)
    rows = np.stack([pack(checked.gains_of(c)) for c in checked.candidates])
    n = rows.shape[0]
    args = (controller.kind, controller.model_vector, rows, [checked.plant], np.zeros(n, int), np.full(n, 23.0))
    score_runs(*args[:2], rows[:1], *args[3:4], np.zeros(1, int), np.full(1, 23.0), checked.trajectory)  # load
    kernel_s = job_s = math.inf
    for _ in range(repeats):  # interleaved, best of each: a shared machine's bursts hit both alike
        start = time.perf_counter()
        score_runs(*args, checked.trajectory)
        kernel_s = min(kernel_s, time.perf_counter() - start)
        start = time.perf_counter()
        jobs.run(checked, LocalExecutor())
        job_s = min(job_s, time.perf_counter() - start)
    return {"tuning_runs": n, "kernel_runs_per_s": n / kernel_s, "job_runs_per_s": n / job_s}


AXES: dict[str, tuple[list[dict[str, Any]], dict[str, float]]] = {
    "fuzzy": ([{"name": "g1", "low": 0.2, "high": 0.9}, {"name": "h", "low": 0.3, "high": 1.5}], {"g2": 0.6}),
    "pid": ([{"name": "k_p", "low": 0.6, "high": 3.0}, {"name": "k_i", "low": 0.5, "high": 5.0}], {"k_d": 0.0}),
}


def schedule_vs_fixed(controller: str, side: int, at_kg: float = 34.0) -> dict:
    """A schedule tuned at 11, 23 and 45 kg and the best fixed gains over those three, both run at at_kg
    beside the grid there; J (eq 18) over that whole set (bench/bench_schedule.py)."""
    axes, fixed = AXES[controller]
    spec = TuningSpec.model_validate(
        {
            "controller": controller,
            "gains": [{**a, "points": side} for a in axes],
            "fixed_gains": fixed,
            "payloads_kg": [11.0, 23.0, 45.0],
        }
    )
    checked = plan(spec)
    result = jobs.run(checked, LocalExecutor())
    knots = [(p["payload_kg"], checked.gains_of(p["best"]["j"]["gains"])) for p in result["per_payload"]]
    schedule = GainSchedule(payloads_kg=tuple(m for m, _ in knots), gains=tuple(g for _, g in knots))
    scheduled = schedule.at(at_kg)
    best_fixed = checked.gains_of(result["best_over_payloads"]["gains"])
    grid = [checked.gains_of(c) for c in checked.candidates]
    sets = [scheduled, best_fixed, *grid]
    c = checked.controller(checked.base)
    rows = np.stack([pack(g) for g in sets])
    n = rows.shape[0]
    scores = score_runs(
        c.kind, c.model_vector, rows, [checked.plant], np.zeros(n, int), np.full(n, at_kg), checked.trajectory
    )
    j = combined_score(scores[:, NU], scores[:, OMEGA])
    names = [str(a["name"]) for a in axes]
    return {
        "scheduled_gains": {k: round(float(getattr(scheduled, k)), 4) for k in names},
        "best_fixed_gains": {k: round(float(getattr(best_fixed, k)), 4) for k in names},
        "j_scheduled": float(j[0]),
        "j_best_fixed": float(j[1]),
        "j_grid_best_at_34": float(j[2:].min()),
        "schedule_at_least_as_good": bool(j[0] <= j[1]),
    }
