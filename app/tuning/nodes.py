"""The local tuning cluster's Dask parts (app.tuning.cluster starts them): its scheduler and workers,
which serve no HTTP, and the plugin that lowers its workers' priority. Apart from app.tuning.cluster so
that the cluster process watches its parent before it imports Dask (seconds on a loaded machine)."""

from __future__ import annotations

from typing import Any

import numpy as np
from distributed import Scheduler, Worker, WorkerPlugin

from app.tuning.cluster import lower_priority


class LowPriority(WorkerPlugin):
    """A Dask worker plugin: lower_priority at worker start, then a tiny batch to load the compiled kernels."""

    name = "pamlab-low-priority"

    def __init__(self, nice: int) -> None:
        self.nice = nice

    def setup(self, worker: Any) -> None:
        lower_priority(self.nice)
        warm_up()


def warm_up() -> None:
    """Load (or compile) the scored batch kernel with one 0.2-s run."""
    from pamcore.batch import score_runs
    from pamcore.controllers import make_controller
    from pamcore.plant import default_plant
    from pamcore.trajectory import steps

    c = make_controller("fuzzy")
    short = steps(initial_deg=10.0, steps_deg=[(0.1, 11.0)], duration_s=0.2, ramp_s=0.05)
    score_runs(c.kind, c.model_vector, c.gain_vector[None, :], [default_plant()], np.zeros(1, int), np.ones(1), short)


class _NoHTTP:
    """No HTTP server at all: Dask starts one in every scheduler and worker even with the dashboard off
    (/health, /info, /metrics, answering anyone on the machine without sign-in); pamlab reads none of it."""

    def start_http_server(self, *args: Any, **kwargs: Any) -> None:
        pass


class QuietScheduler(_NoHTTP, Scheduler):
    pass


class QuietWorker(_NoHTTP, Worker):
    pass
