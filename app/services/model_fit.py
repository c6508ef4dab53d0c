"""The identification job itself, away from the web process: on a tuning-cluster worker (Dask), or in a
process of its own when the service runs no cluster. Pure computation on what the service read from the
database (pamcore/identify/); the result is plain data for the plant_models row.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import time
import traceback
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

log = logging.getLogger("pamlab.models")
PROCESS_NICE = 10  # as the tuning cluster's workers: a fit yields the cores to the control process


def _plan(job: dict[str, Any]) -> Any:
    """The job's checked plan (pamcore.identify.starts.Plan): its runs, parameters and start vectors."""
    from pamcore.identify import RecordedRun
    from pamcore.identify.starts import make_plan
    from pamcore.plant import plant_preset

    return make_plan(
        [RecordedRun(**r) for r in job["runs"]],
        plant_preset(job["base"]),
        job["parameters"],
        starts=job["starts"],
        seed=job["seed"],
        bounds={k: (float(v[0]), float(v[1])) for k, v in job["bounds"].items()},
    )


def _finish(plan: Any, fits: list[Any], holdout: list[dict[str, Any]]) -> dict[str, Any]:
    from pamcore.identify import RecordedRun
    from pamcore.identify.fit import finish

    return finish(plan, fits, [RecordedRun(**r) for r in holdout]).as_dict()


def fit(job: dict[str, Any]) -> dict[str, Any]:
    """Fit job["parameters"] of job["base"] to job["runs"], score on job["holdout"] (each a RecordedRun's
    fields as arrays), the starts in turn; the answer is Identification.as_dict() with the replays counted
    and the time taken."""
    from pamcore.identify.starts import local_starts

    started = time.perf_counter()
    plan = _plan(job)
    out = _finish(plan, local_starts(plan), job["holdout"])
    out["elapsed_s"] = time.perf_counter() - started
    return out


def _start_on_worker(plan: Any, k: int) -> tuple[Any, str]:
    """Start k of the plan, and the worker that solved it."""
    from distributed import get_worker

    from pamcore.identify.starts import solve_start

    return solve_start(plan, k), get_worker().address


def _finish_on_worker(plan: Any, solved: list[tuple[Any, str]], holdout: list[dict[str, Any]]) -> dict[str, Any]:
    out = _finish(plan, [fit for fit, _ in solved], holdout)
    out["start_workers"] = sorted({where for _, where in solved})
    return out


def fit_on_cluster(client: Any, job: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    """fit(job) with its starts spread over the cluster's workers (start k asked of worker k mod n, any
    other taking it if that one is busy) and the best of them finished in one more task there; the same
    answer as fit(job), whose starts run in turn. Only the plan (checks, no replay) is made here."""
    started = time.perf_counter()
    plan = _plan(job)
    workers = sorted(client.scheduler_info()["workers"]) or [None]
    shared = client.scatter(plan, broadcast=True)
    starts = [
        client.submit(
            _start_on_worker,
            shared,
            k,
            pure=False,
            workers=[workers[k % len(workers)]] if workers[0] is not None else None,
            allow_other_workers=True,
        )
        for k in range(plan.starts)
    ]
    finished = client.submit(_finish_on_worker, shared, starts, job["holdout"], pure=False)
    out: dict[str, Any] = finished.result(timeout=timeout_s)
    out["elapsed_s"] = time.perf_counter() - started
    return out


def _child(conn: Connection, job: dict[str, Any]) -> None:
    with contextlib.suppress(OSError):
        os.nice(PROCESS_NICE)
    try:
        conn.send(("done", fit(job)))
    except Exception as exc:
        conn.send(("failed", f"{type(exc).__name__}: {exc}", traceback.format_exc(limit=5)))
    finally:
        conn.close()


def fit_in_process(job: dict[str, Any], timeout_s: float) -> dict[str, Any]:
    """fit(job) in a spawned, niced process of its own (daemonic: it ends with the service); RuntimeError
    with the job's error when it fails, dies or outlasts timeout_s."""
    ctx = multiprocessing.get_context("spawn")
    ours, theirs = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_child, args=(theirs, job), name="pamlab-identify", daemon=True)
    process.start()
    theirs.close()
    deadline = time.monotonic() + timeout_s
    try:
        while True:
            if ours.poll(0.5):
                try:
                    message = ours.recv()
                except EOFError:
                    raise RuntimeError(f"the fit's process ended without an answer (exit {process.exitcode})") from None
                if message[0] == "done":
                    result: dict[str, Any] = message[1]
                    return result
                log.warning("identification failed: %s", message[2])
                raise RuntimeError(message[1])
            if not process.is_alive() and not ours.poll(0):
                raise RuntimeError(f"the fit's process ended without an answer (exit {process.exitcode})")
            if time.monotonic() > deadline:
                raise RuntimeError(f"the fit took longer than {timeout_s:g} s")
    finally:
        ours.close()
        process.join(1.0)
        if process.is_alive():
            process.kill()
            process.join(5.0)


def job_arrays(run: Any) -> dict[str, Any]:
    """A RecordedRun's fields as the job carries them."""
    return {
        "t": np.asarray(run.t),
        "u": np.asarray(run.u),
        "theta": np.asarray(run.theta),
        "pressure": np.asarray(run.pressure),
        "payload_kg": np.asarray(run.payload_kg),
        "name": run.name,
    }
