"""One tuning job from its row to its result: checked, stored point by point, finished with a status.
The command line and the service both run jobs through here."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from app.schemas.tuning import TuningSpec
from app.tuning import jobs
from app.tuning.evaluation import Cancelled, Progress
from app.tuning.spec import Plan, plan
from app.tuning.store import TuningStore, optuna_storage
from app.tuning.work import Executor
from pamcore.plant import PlantParams

log = logging.getLogger("pamlab.tuning")


class StoreSink:
    """Points into the database as each chunk completes; progress to a callback."""

    def __init__(self, store: TuningStore, job_id: int, on_progress: Callable[[int, Progress], None] | None) -> None:
        self.store = store
        self.job_id = job_id
        self.on_progress = on_progress
        self._elapsed = 0.0

    def points(self, rows: list[dict[str, Any]]) -> None:
        self.store.add_points(self.job_id, rows, self._elapsed)

    def progress(self, progress: Progress) -> None:
        self._elapsed = progress.elapsed_s
        if self.on_progress is not None:
            self.on_progress(self.job_id, progress)

    def set_j(self, j: dict[int, float]) -> None:
        self.store.set_j(self.job_id, j)

    def drop(self, idx: list[int]) -> None:
        self.store.drop_points(self.job_id, idx)


def submit(store: TuningStore, operator: str, spec: TuningSpec, stored: PlantParams | None = None) -> tuple[int, Plan]:
    """Check the spec (Invalid if it is refused: then nothing is stored) and queue the job; `stored`: the
    plant of the stored model it names."""
    checked = plan(spec, stored)
    return store.create(operator, spec.model_dump(mode="json"), checked.runs_total), checked


def execute(
    store: TuningStore,
    job_id: int,
    checked: Plan,
    executor: Executor,
    database_url: str,
    cancelled: Callable[[], bool] = lambda: False,
    on_progress: Callable[[int, Progress], None] | None = None,
    resume: bool = False,
) -> str:
    """Run a queued job to its end; returns its final status (completed, cancelled or failed).
    resume: an interrupted Optuna job goes on from its stored points and study (TuningStore.requeue)."""
    optuna = checked.spec.kind == "optuna"
    study_name = f"pamlab-tuning-{job_id}" if optuna else None
    store.start(job_id, study_name)
    sink = StoreSink(store, job_id, on_progress)
    try:
        storage = optuna_storage(database_url) if optuna else None
        previous = store.points(job_id) if resume else None
        result = jobs.run(checked, executor, sink, cancelled, storage, study_name, previous)
    except Cancelled:
        store.finish(job_id, "cancelled", "cancelled", None, sink._elapsed)
        return "cancelled"
    except Exception as exc:  # a job's failure is the job's, not the service's
        log.exception("tuning job %s failed", job_id)
        store.finish(job_id, "failed", f"{type(exc).__name__}: {exc}", None, sink._elapsed)
        return "failed"
    store.finish(job_id, "completed", None, result, result.get("elapsed_s", sink._elapsed))
    return "completed"
