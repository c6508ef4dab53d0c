"""Tuning through a running `pamlab serve`: the Fig 5 job's time through the API, and the control loop's
period error with and without tuning jobs at full speed beside lift runs, measured in this one run.

    python bench/bench_tuning_service.py [--seconds 20] [--no-realtime]

Phases, one after another on one service (lift-hold-return runs at 23 kg all along):
1. the Fig 5 job (fuzzy, 23 kg, g2 0.6, 21 x 21 g1 x h, 25-s runs) alone: submit -> completed, wall time;
2. S seconds of lifts alone: the loop's period error from every tick in the telemetry ring;
3. S seconds of lifts with Fig 5 jobs submitted back to back: the same figures.
Targets (issue 10): the job within 5 s; p99 period error with jobs within 0.1 ms of without.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from pathlib import Path

import httpx
import numpy as np

from app.control.shared.ring import INDEX, TelemetryRing
from app.tuning.bench import fig5_spec

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_loop import _drive, _read_ring
from service import Service, lift_run, service

LIFT_RUN = lift_run("ff+fuzzy", 23.0)


def _job(http: httpx.Client) -> tuple[float, dict]:
    start = time.perf_counter()
    job = http.post("/api/tuning", json=fig5_spec().model_dump(mode="json")).json()
    while job["status"] in ("queued", "running"):
        time.sleep(0.05)
        job = http.get(f"/api/tuning/{job['id']}").json()
    return time.perf_counter() - start, job


async def _jobs_for(http: httpx.Client, seconds: float, done: list[float]) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        elapsed, job = await asyncio.to_thread(_job, http)
        if job["status"] == "completed":
            done.append(elapsed)


async def _phase(svc: Service, http: httpx.Client, ring: TelemetryRing, seconds: float, jobs: bool) -> dict:
    rows: list[np.ndarray] = []
    lost: list[int] = []
    done: list[float] = []
    why: set[str] = set()
    ring.read_new()
    tasks = [_drive(svc.base, svc.token, seconds, LIFT_RUN, why), _read_ring(ring, seconds, rows, lost)]
    if jobs:
        tasks.append(_jobs_for(http, seconds, done))
    await asyncio.gather(*tasks)
    all_rows = np.concatenate(rows)
    moving = all_rows[all_rows[:, INDEX["state"]] == 1]  # RUNNING ticks
    period = np.abs(all_rows[:, INDEX["period_error"]]) * 1e3
    return {
        "ticks": int(len(period)),
        "running_ticks": int(len(moving)),
        "period_error_p50_ms": float(np.percentile(period, 50)),
        "period_error_p99_ms": float(np.percentile(period, 99)),
        "period_error_max_ms": float(period.max()),
        "overruns": int(all_rows[:, INDEX["overrun"]].sum()),
        "tuning_jobs_completed": len(done),
        "tuning_job_s": done,
        "refusals_and_latches": sorted(why),
        "load_average_1min": os.getloadavg()[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--no-realtime", action="store_true")
    args = parser.parse_args()
    with service(realtime=not args.no_realtime) as svc:
        http = svc.client()
        svc.cluster()
        ring = TelemetryRing(svc.status()["telemetry_ring"])
        fig5_s, fig5 = _job(http)
        best = fig5["result"]["per_payload"][0]["best"]["j"]["gains"]
        without = asyncio.run(_phase(svc, http, ring, args.seconds, jobs=False))
        beside = asyncio.run(_phase(svc, http, ring, args.seconds, jobs=True))
        ring.close()
    result = {
        "fig5_job_through_api_s": fig5_s,
        "fig5_status": fig5["status"],
        "fig5_j_optimum": best,
        "loop_without_tuning": without,
        "loop_with_tuning": beside,
        "p99_change_ms": beside["period_error_p99_ms"] - without["period_error_p99_ms"],
        "goals": {"fig5_job_s": 5.0, "p99_change_ms": 0.1},
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
