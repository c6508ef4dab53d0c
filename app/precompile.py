"""Compile the numba kernels of the service into their on-disk cache ahead of its first start:
`python -m app.precompile`, which scripts/setup.sh runs after an install or an edit of pamcore.

A cold cache is compiled at start-up otherwise, by the web process and again by the control process's
warm-up, a minute and more on a loaded machine: longer than the control process's start limit
(PAMLAB_START_TIMEOUT_S) could allow. The cache is keyed by pamcore's sources (pamcore/__init__.py), so
it is valid until pamcore changes.

The three processes' warm-ups compile in parallel, one process each, as many at once as there are cores:
numba writes each cache file under a new name and renames it into place, so two processes compiling
the same function leave one whole entry.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor


def warm_web() -> None:
    """The web process's (RunService.warm_up): the holding check, a trajectory preview, an admission."""
    from app.schemas.api import RunCreate
    from app.schemas.motion import LiftHoldReturnSpec
    from app.services.admission import Admission
    from app.services.control import check_holdable
    from app.services.runs import WARM_UP_TRAJECTORY, preview
    from app.settings import Settings
    from app.wiring import loop_config

    run = RunCreate(payload_kg=10.0, controller="ff+fuzzy")
    check_holdable(run.trajectory.to_pamcore().angle_range()[1], run.payload_kg)
    preview(LiftHoldReturnSpec(), 20.0)
    served = loop_config(Settings())
    admission = Admission.for_loop(served, 1.0 / served.rate_hz)
    admission.predict("ff+fuzzy", {}, WARM_UP_TRAJECTORY.to_pamcore(), 10.0)  # its closed-loop kernel


def warm_control() -> None:
    """The control process's: every controller's paths."""
    from app.control.proc.process import warm_up
    from app.settings import Settings
    from app.wiring import loop_config

    config = loop_config(Settings())
    warm_up(1.0 / config.rate_hz, config)


def warm_tuning() -> None:
    """The tuning workers': the scored batch kernel."""
    from app.tuning.nodes import warm_up

    warm_up()


WARM_UPS: dict[str, Callable[[], None]] = {"web": warm_web, "control": warm_control, "tuning": warm_tuning}


def _timed(name: str) -> float:
    began = time.monotonic()
    WARM_UPS[name]()
    return time.monotonic() - began


def compile_kernels(processes: int | None = None) -> dict[str, float]:
    """Run what each process warms up at its start (the same calls, so the same specialisations are
    cached), each in a process of its own; seconds taken by each."""
    workers = max(1, min(len(WARM_UPS), processes or os.cpu_count() or 1))
    context = multiprocessing.get_context("spawn")  # a fresh interpreter, as the service's processes are
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {name: pool.submit(_timed, name) for name in WARM_UPS}
        return {name: future.result() for name, future in futures.items()}


if __name__ == "__main__":
    print("pamlab: compiling the numba kernels into their cache ...", file=sys.stderr, flush=True)
    began = time.monotonic()
    seconds = compile_kernels()
    print(
        "pamlab: kernels compiled and cached ("
        + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
        + f"; {time.monotonic() - began:.1f} s in all)",
        file=sys.stderr,
    )
