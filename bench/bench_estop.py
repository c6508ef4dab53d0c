"""E-stop latency: POST /api/estop -> the first tick in ESTOP, as the loop stamped it in the ring.

    python bench/bench_estop.py [--trials 200] [--hogs 2] [--clients 10] [--poll-hz 50] [--nice -10]
                                [--before DIR] [--rounds 1] [--client-nice 0]

Measures the same trials side by side in one run: on the idle service, then under the soak's load (CPU hogs
on both cores, WebSocket clients, status polling), once for each web-process niceness given (`--nice`,
PAMLAB_WEB_NICE: 0 is what the service ran at before it raised its own priority) and, with `--before`, for
the service of another source tree too (the code before a change: `git archive REV app | tar -x -C DIR` over
a copy of this tree, so that its compiled kernels are cached), alternated `--rounds` times so that a
shared machine's slow spells hit both. The load comes from its own process, so that the measuring client
never waits for the load generators' GIL. Prints p50/p99/max of the latency to the ESTOP tick and of the
HTTP round trip. Goals: p99 <= 20 ms idle, <= 10 ms loaded. `--client-nice -15` (root) keeps the
measuring client's own waits for a core, on a machine loaded by other work, out of the figures.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

import httpx
import numpy as np
from loadgen import cpu_hogs, poll_status, websocket_clients
from service import Service, service

from app.control.shared.ring import INDEX, TelemetryRing
from app.control.shared.safety import State

GOAL_P99_MS = 20.0
GOAL_LOADED_P99_MS = 10.0


def _trials(svc: Service, ring: TelemetryRing, trials: int, client_nice: int = 0) -> dict[str, float]:
    to_tick, round_trip = [], []
    # this thread only, and only while it measures: the service, the hogs and the load keep their own
    usual = os.getpriority(os.PRIO_PROCESS, 0)
    os.setpriority(os.PRIO_PROCESS, 0, client_nice or usual)
    try:
        return _timed(svc, ring, trials, to_tick, round_trip)
    finally:
        os.setpriority(os.PRIO_PROCESS, 0, usual)


def _timed(
    svc: Service, ring: TelemetryRing, trials: int, to_tick: list[float], round_trip: list[float]
) -> dict[str, float]:
    with httpx.Client(base_url=svc.base, headers=svc.headers) as http:
        for _ in range(trials):
            http.post("/api/reset")
            ring.read_new()
            sent = time.time()
            http.post("/api/estop").raise_for_status()
            answered = time.time()
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                rows = ring.read_new().rows
                hit = np.nonzero(rows[:, INDEX["state"]] == State.ESTOP)[0]
                if hit.size:
                    to_tick.append(rows[hit[0], INDEX["wall"]] - sent)
                    break
                time.sleep(0.001)
            round_trip.append(answered - sent)
        http.post("/api/reset")

    def stats(values: list[float]) -> dict[str, float]:
        ms = np.array(values) * 1e3
        return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max())}

    return {"trials": trials, "to_estop_tick_ms": stats(to_tick), "http_round_trip_ms": stats(round_trip)}  # type: ignore[dict-item]


def _load_process(svc: Service, clients: int, poll_hz: float, seconds: float) -> None:
    async def load() -> None:
        await asyncio.gather(websocket_clients(svc, clients, seconds), poll_status(svc, poll_hz, seconds))

    asyncio.run(load())


def _loaded(svc: Service, ring: TelemetryRing, args: argparse.Namespace) -> dict[str, float]:
    seconds = 1.5 + args.trials * 0.05
    load = mp.get_context("spawn").Process(target=_load_process, args=(svc, args.clients, args.poll_hz, seconds))
    with cpu_hogs(args.hogs):
        load.start()
        time.sleep(1.0)  # the clients connected and streaming
        result = _trials(svc, ring, args.trials, args.client_nice)
        load.join(seconds + 30.0)
    return result


def _measure(label: str, tree: Path | None, nice: int, args: argparse.Namespace) -> dict[str, object]:
    with service({"PAMLAB_WEB_NICE": str(nice)}, tree) as svc:
        ring = TelemetryRing(svc.status()["telemetry_ring"])
        idle = _trials(svc, ring, args.trials, args.client_nice)
        loaded = _loaded(svc, ring, args)
        ring.close()
    return {"code": label, "web_nice": nice, "idle": idle, "loaded": loaded}


def _p99(results: list[dict[str, object]], code: str, nice: int, case: str) -> float:
    values = [r[case]["to_estop_tick_ms"]["p99"] for r in results if r["code"] == code and r["web_nice"] == nice]  # type: ignore[index]
    return float(np.median(values))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--clients", type=int, default=10)
    parser.add_argument("--poll-hz", type=float, default=50.0)
    parser.add_argument("--nice", type=int, nargs="+", default=[-10], help="web-process niceness to compare")
    parser.add_argument("--before", type=Path, help="a source tree of the code before, measured beside this one")
    parser.add_argument("--rounds", type=int, default=1, help="each configuration this many times, alternated")
    parser.add_argument("--client-nice", type=int, default=0, help="niceness of this measuring process")
    args = parser.parse_args()
    codes: list[tuple[str, Path | None]] = [("before", args.before)] if args.before else []
    codes.append(("this", None))
    results = [
        _measure(label, tree, nice, args) for _ in range(args.rounds) for label, tree in codes for nice in args.nice
    ]
    summary = {
        f"{label} nice {nice}": {case: _p99(results, label, nice, case) for case in ("idle", "loaded")}
        for label, _ in codes
        for nice in args.nice
    }
    this = summary[f"this nice {args.nice[-1]}"]
    out: dict[str, object] = {
        "results": results,
        "load": {"cpu_hogs": args.hogs, "websocket_clients": args.clients, "poll_hz": args.poll_hz},
        "client_nice": args.client_nice,
        "p99_to_estop_tick_ms (median over rounds)": summary,
        "goal_idle_p99_ms": GOAL_P99_MS,
        "goal_loaded_p99_ms": GOAL_LOADED_P99_MS,
        "meets_goals": this["idle"] <= GOAL_P99_MS and this["loaded"] <= GOAL_LOADED_P99_MS,
    }
    if args.before:
        before = summary[f"before nice {args.nice[-1]}"]
        out["loaded_p99_ratio_before_to_this"] = before["loaded"] / this["loaded"]
        out["idle_p99_ratio_before_to_this"] = before["idle"] / this["idle"]
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
