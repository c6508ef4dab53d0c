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
from pamcore.batch import score_runs
from pamcore.controllers.gains import pack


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


def tuning_figures(runs: int = 100) -> dict[str, Any]:
    side = max(2, math.isqrt(runs))
    checked = plan(fig5_spec(side))
    controller = checked.controller(checked.base)
    rows = np.stack([pack(checked.gains_of(c)) for c in checked.candidates])
    n = rows.shape[0]
    args = (controller.kind, controller.model_vector, rows, [checked.plant], np.zeros(n, int), np.full(n, 23.0))
    score_runs(*args[:2], rows[:1], *args[3:4], np.zeros(1, int), np.full(1, 23.0), checked.trajectory)  # load
    start = time.perf_counter()
    score_runs(*args, checked.trajectory)
    kernel_s = time.perf_counter() - start
    start = time.perf_counter()
    jobs.run(checked, LocalExecutor())
    job_s = time.perf_counter() - start
    return {"tuning_runs": n, "kernel_runs_per_s": n / kernel_s, "job_runs_per_s": n / job_s}
