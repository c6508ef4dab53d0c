"""Compile the numba kernels of the service into their on-disk cache ahead of its first start:
`python -m app.precompile`, which scripts/setup.sh runs after an install or an edit of pamcore.

A cold cache is compiled at start-up otherwise, by the web process and again by the control process's
warm-up, a minute and more on a loaded machine: longer than the control process's start limit
(PAMLAB_START_TIMEOUT_S) could allow. The cache is keyed by pamcore's sources (pamcore/__init__.py), so
it is valid until pamcore changes.
"""

from __future__ import annotations

import sys
import time


def compile_kernels() -> dict[str, float]:
    """Run what each process warms up at its start (the same calls, so the same specialisations are
    cached); seconds taken by each."""
    from app.control.proc.process import warm_up as control_warm_up
    from app.schemas.api import RunCreate
    from app.schemas.motion import LiftHoldReturnSpec
    from app.services.admission import Admission
    from app.services.control import check_holdable
    from app.services.runs import WARM_UP_TRAJECTORY, preview
    from app.settings import Settings
    from app.tuning.nodes import warm_up as tuning_warm_up
    from app.wiring import loop_config

    settings = Settings()
    taken = {}
    began = time.monotonic()
    # the web process's (RunService.warm_up): the holding check, a trajectory preview, an admission
    run = RunCreate(payload_kg=10.0, controller="ff+fuzzy")
    check_holdable(run.trajectory.to_pamcore().angle_range()[1], run.payload_kg)
    preview(LiftHoldReturnSpec(), 20.0)
    served = loop_config(settings)
    admission = Admission.for_loop(served, 1.0 / served.rate_hz)
    admission.predict("ff+fuzzy", {}, WARM_UP_TRAJECTORY.to_pamcore(), 10.0)  # its closed-loop kernel
    taken["web"] = time.monotonic() - began
    began = time.monotonic()
    config = loop_config(settings)
    control_warm_up(1.0 / config.rate_hz, config)  # the control process's: every controller's paths
    taken["control"] = time.monotonic() - began
    began = time.monotonic()
    tuning_warm_up()  # the tuning workers': the scored batch kernel
    taken["tuning"] = time.monotonic() - began
    return taken


if __name__ == "__main__":
    print("pamlab: compiling the numba kernels into their cache ...", file=sys.stderr, flush=True)
    seconds = compile_kernels()
    print(
        "pamlab: kernels compiled and cached (" + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items()) + ")",
        file=sys.stderr,
    )
