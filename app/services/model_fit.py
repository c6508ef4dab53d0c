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


def fit(job: dict[str, Any]) -> dict[str, Any]:
    """Fit job["parameters"] of job["base"] to job["runs"], score on job["holdout"] (each a RecordedRun's
    fields as arrays); the answer is Identification.as_dict() with the replays counted and the time taken."""
    from pamcore.identify import RecordedRun, identify
    from pamcore.plant import plant_preset

    started = time.perf_counter()
    runs = [RecordedRun(**r) for r in job["runs"]]
    holdout = [RecordedRun(**r) for r in job["holdout"]]
    result = identify(
        runs,
        holdout,
        plant_preset(job["base"]),
        job["parameters"],
        starts=job["starts"],
        seed=job["seed"],
        bounds={k: (float(v[0]), float(v[1])) for k, v in job["bounds"].items()},
    )
    out = result.as_dict()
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
