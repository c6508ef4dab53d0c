"""E-stop latency: POST /api/estop -> the first tick in ESTOP, as the loop stamped it in the ring.

    python bench/bench_estop.py [--trials 200] [--hogs 2] [--clients 10] [--poll-hz 50]

Measures the same trials twice in one run, side by side: on the idle service, then under the soak's load
(CPU hogs on both cores, WebSocket clients, status polling). Prints p50/p99/max of the latency to the
ESTOP tick and of the HTTP round trip. The goal without load: p99 <= 20 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import threading
import time

import httpx
import numpy as np
from loadgen import Service, cpu_hogs, poll_status, service, websocket_clients

from app.control.ring import INDEX, TelemetryRing
from app.control.supervisor import State

GOAL_P99_MS = 20.0


def _trials(svc: Service, ring: TelemetryRing, trials: int) -> dict[str, float]:
    to_tick, round_trip = [], []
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


def _loaded(svc: Service, ring: TelemetryRing, args: argparse.Namespace) -> dict[str, float]:
    out: dict[str, dict[str, float]] = {}

    def measure() -> None:
        out["result"] = _trials(svc, ring, args.trials)

    worker = threading.Thread(target=measure)
    with cpu_hogs(args.hogs):
        worker.start()

        async def load() -> None:
            seconds = 0.5 + args.trials * 0.05
            await asyncio.gather(websocket_clients(svc, args.clients, seconds), poll_status(svc, args.poll_hz, seconds))

        asyncio.run(load())
        worker.join()
    return out["result"]


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--clients", type=int, default=10)
    parser.add_argument("--poll-hz", type=float, default=50.0)
    args = parser.parse_args()
    with service() as svc:
        ring = TelemetryRing(svc.status()["telemetry_ring"])
        idle = _trials(svc, ring, args.trials)
        loaded = _loaded(svc, ring, args)
        ring.close()
    print(
        json.dumps(
            {
                "idle": idle,
                "loaded": {**loaded, "cpu_hogs": args.hogs, "websocket_clients": args.clients, "poll_hz": args.poll_hz},
                "goal_idle_p99_ms": GOAL_P99_MS,
                "meets_goal": idle["to_estop_tick_ms"]["p99"] <= GOAL_P99_MS,  # type: ignore[index]
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
