"""Identification through a running `pamlab serve` on the tuning cluster: the wall time of a fit of five
recorded runs, and the control loop's period error with and without a fit running, measured in this one run.

    python bench/bench_identify.py [--seconds 20] [--seed 1] [--starts 2] [--no-realtime]

The service's simulated rig runs a hidden plant (pamcore/identify/hidden.py: paper-sim with eight
parameters moved 10-40 % and the hysteresis memory on, PAMLAB_SIM_PLANT_FILE), with its local Dask cluster
(PAMLAB_DASK_WORKERS, default the cores). Phases, one after another on one service:
1. five lift-hold-return runs recorded (0, 15, 30, 45 kg fitted, 23 kg held out);
2. the fit alone: POST /api/models (base hysteretic, ten parameters, --starts spread over the workers)
   -> done, wall time through the API and the job's own elapsed_s;
3. S seconds of lifts alone: the loop's period error from every tick in the telemetry ring;
4. S seconds of lifts with fits submitted back to back: the same figures.
Goals (issue 21): the fit <= 60 s on 2 cores; p99 period error with a fit within 0.1 ms of without.
The machine's load average is printed with the figures: on a shared machine they are pessimistic.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from app.control.shared.ring import INDEX, TelemetryRing
from pamcore.identify.hidden import HYSTERETIC_PARAMETERS, hidden_plant
from pamcore.plant import default_plant
from pamcore.plant_file import overrides_of

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_loop import _read_ring
from service import Service, lift_run, service

GOALS = {"fit_s": 60.0, "p99_change_ms": 0.1}
FITTED_KG = (0.0, 15.0, 30.0, 45.0)
HELD_OUT_KG = 23.0


def _run_body(payload_kg: float) -> dict:
    # LIFT is admitted under FF + fuzzy on the hidden plants too (tests/app/test_identify_emulator.py)
    return lift_run("ff+fuzzy", payload_kg)


def _record(http: httpx.Client, payload_kg: float) -> int:
    created = http.post("/api/runs", json=_run_body(payload_kg))
    if created.status_code != 201:
        raise RuntimeError(f"run at {payload_kg} kg refused: {created.text[:600]}")
    run_id = int(created.json()["id"])
    while (run := http.get(f"/api/runs/{run_id}").json())["status"] in ("pending", "running"):
        time.sleep(0.25)
    if run["status"] != "completed":
        raise RuntimeError(f"run {run_id} ended {run['status']}: {run.get('status_reason')}")
    return run_id


def _fit(http: httpx.Client, name: str, runs: list[int], held: int, starts: int) -> tuple[float, dict]:
    body = {
        "name": name,
        "runs": runs,
        "holdout_runs": [held],
        "base": "hysteretic",
        "parameters": list(HYSTERETIC_PARAMETERS),
        "starts": starts,
    }
    began = time.perf_counter()
    http.post("/api/models", json=body).raise_for_status()
    while (model := http.get(f"/api/models/{name}").json())["status"] in ("queued", "running"):
        time.sleep(0.1)
    return time.perf_counter() - began, model


async def _lifts(http: httpx.AsyncClient, seconds: float) -> int:
    """Start a lift whenever the rig is idle, so the loop works while it is measured."""
    runs = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if (await http.get("/api/status")).json()["state"] == "IDLE":
            runs += (await http.post("/api/runs", json=_run_body(23.0))).status_code == 201
        await asyncio.sleep(0.5)
    return runs


async def _fits(http: httpx.Client, seconds: float, fit: dict, done: list[float]) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        elapsed, model = await asyncio.to_thread(_fit, http, **fit)
        if model["status"] == "done":
            done.append(elapsed)


async def _phase(svc: Service, http: httpx.Client, ring: TelemetryRing, seconds: float, fit: dict | None) -> dict:
    rows: list[np.ndarray] = []
    lost: list[int] = []
    done: list[float] = []
    ring.read_new()
    async with httpx.AsyncClient(base_url=svc.base, headers=svc.headers, timeout=30) as ahttp:
        tasks = [_lifts(ahttp, seconds), _read_ring(ring, seconds, rows, lost)]
        if fit is not None:
            tasks.append(_fits(http, seconds, fit, done))
        await asyncio.gather(*tasks)
    every = np.concatenate(rows)
    period = np.abs(every[:, INDEX["period_error"]]) * 1e3
    return {
        "ticks": int(len(period)),
        "running_ticks": int(np.sum(every[:, INDEX["state"]] == 1)),
        "period_error_p50_ms": float(np.percentile(period, 50)),
        "period_error_p99_ms": float(np.percentile(period, 99)),
        "period_error_max_ms": float(period.max()),
        "overruns": int(every[:, INDEX["overrun"]].sum()),
        "ring_rows_lost": int(sum(lost)),
        "fits_completed": len(done),
        "fit_s": done,
        "load_average_1min": os.getloadavg()[0],
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=1, help="the hidden plant's (pamcore/identify/hidden.py)")
    parser.add_argument("--starts", type=int, default=2)
    parser.add_argument("--no-realtime", action="store_true")
    args = parser.parse_args()
    hidden = hidden_plant(args.seed).plant
    with tempfile.TemporaryDirectory() as tmp:
        plant_file = Path(tmp) / "hidden.json"
        plant_file.write_text(json.dumps(overrides_of(hidden, default_plant())))
        with service({"PAMLAB_SIM_PLANT_FILE": str(plant_file)}, realtime=not args.no_realtime) as svc:
            http = svc.client()
            cluster = svc.cluster()
            load_before = os.getloadavg()[0]
            runs = [_record(http, kg) for kg in FITTED_KG]
            held = _record(http, HELD_OUT_KG)
            alone_s, alone = _fit(http, "bench", runs, held, args.starts)
            ring = TelemetryRing(svc.status()["telemetry_ring"])
            fit = {"name": "bench", "runs": runs, "held": held, "starts": args.starts}
            without = asyncio.run(_phase(svc, http, ring, args.seconds, None))
            beside = asyncio.run(_phase(svc, http, ring, args.seconds, fit))
            ring.close()
    result = {
        "cluster": cluster,
        "load_average_1min_at_start": load_before,
        "cores": os.cpu_count(),
        "fit_alone": {
            "through_api_s": alone_s,
            "job_elapsed_s": alone["elapsed_s"],
            "ran_on": alone["ran_on"],
            "status": alone["status"],
            "error": alone["error"],
            "evaluations": alone["evaluations"],
            "fit": alone["fit"],
            "identified": sum(bool(v) for v in (alone["identifiable"] or {}).values()),
        },
        "loop_without_fit": without,
        "loop_with_fit": beside,
        "p99_change_ms": beside["period_error_p99_ms"] - without["period_error_p99_ms"],
        "p99_ratio_with_to_without": beside["period_error_p99_ms"] / without["period_error_p99_ms"],
        "fit_s_ratio_to_goal": alone_s / GOALS["fit_s"],
        "goals": GOALS,
    }
    print(json.dumps(result, indent=2, default=str))


if __name__ == "__main__":
    main()
