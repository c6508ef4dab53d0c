"""Control-loop timing under load: `pamlab serve` with N WebSocket clients for S seconds.

    python bench/bench_loop.py [--seconds 60] [--clients 10] [--controller ff+fuzzy] [--payload 23]

Starts the service on a free port with a temporary SQLite database (bench/service.py), runs
lift-hold-return cycles (service.py LIFT, 23 kg, the controller at its default gains) while N clients read telemetry at
50 Hz, and prints, measured in this one run: the loop's period error (p50/p99/max) and overruns, read
from every tick in the telemetry ring, the tick's execution time (p99 over every tick and over the
RUNNING ones, where the controller computes), and the latency from the sample's stamp in the loop to its
receipt by a client (p50/p95), against the goals.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import time

import httpx
import numpy as np
import websockets
from service import lift_run, service

from app.control.shared.ring import INDEX, TelemetryRing

GOALS = {"period_error_p99_ms": 0.25, "overruns": 0, "latency_p95_ms": 50.0, "exec_time_p99_ms": 0.25}


async def _client(url: str, token: str, seconds: float, latencies: list[float]) -> int:
    received = 0
    async with websockets.connect(url, max_size=None) as ws:
        await ws.send(json.dumps({"token": token}))  # signed in by the first message
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                continue
            now = time.time()
            message = json.loads(raw)
            if message["type"] == "telemetry":
                received += len(message["samples"])
                latencies.extend(now - s["wall"] for s in message["samples"])
    return received


async def _drive(base: str, token: str, seconds: float, run: dict[str, object], why: set[str]) -> int:
    """Start a run whenever the rig is idle, so the loop works while it is measured; what refused a run or
    latched the loop goes into why (a bench that ran no run measured an idle loop, and says so)."""
    runs = 0
    async with httpx.AsyncClient(base_url=base, headers={"Authorization": f"Bearer {token}"}) as http:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            status = (await http.get("/api/status")).json()
            if status["state"] == "IDLE":
                r = await http.post("/api/runs", json=run)
                runs += r.status_code == 201
                if r.status_code != 201:
                    why.add(f"run refused ({r.status_code}): {r.text[:300]}")
            elif status["state"] != "RUNNING":
                why.add(f"{status['state']}: {status.get('reason')}")
            await asyncio.sleep(1.0)
    return runs


async def _read_ring(ring: TelemetryRing, seconds: float, rows: list[np.ndarray], lost: list[int]) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        batch = ring.read_new()
        rows.append(batch.rows)
        lost.append(batch.dropped)
        await asyncio.sleep(0.5)


async def _measure(
    base: str, token: str, seconds: float, clients: int, ring: TelemetryRing, run: dict[str, object], why: set[str]
) -> tuple[list[float], int, int, np.ndarray, int]:
    latencies: list[float] = []
    rows: list[np.ndarray] = []
    lost: list[int] = []
    ws_url = base.replace("http", "ws") + "/ws/telemetry?rate_hz=50"
    results = await asyncio.gather(
        _drive(base, token, seconds, run, why),
        _read_ring(ring, seconds, rows, lost),
        *[_client(ws_url, token, seconds, latencies) for _ in range(clients)],
    )
    return latencies, results[0], sum(results[2:]), np.concatenate(rows), sum(lost)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--clients", type=int, default=10)
    parser.add_argument("--no-realtime", action="store_true", help="the control process without SCHED_FIFO")
    parser.add_argument("--controller", default="ff+fuzzy", help="the runs' controller (pamlab's names)")
    parser.add_argument("--payload", type=float, default=23.0, help="the runs' payload [kg]")
    args = parser.parse_args()
    run = lift_run(args.controller, args.payload)
    with service(realtime=not args.no_realtime) as svc:
        ring = TelemetryRing(svc.status()["telemetry_ring"])
        ring.read_new()
        why: set[str] = set()
        latencies, runs, samples, rows, lost = asyncio.run(
            _measure(svc.base, svc.token, args.seconds, args.clients, ring, run, why)
        )
        ring.close()
    period = np.abs(rows[:, INDEX["period_error"]]) * 1e3
    exec_ms = rows[:, INDEX["exec_time"]] * 1e3
    running = rows[:, INDEX["state"]] == 1  # State.RUNNING
    lat = np.array(latencies) * 1e3
    result = {
        "seconds": args.seconds,
        "clients": args.clients,
        "controller": args.controller,
        "payload_kg": args.payload,
        "realtime_requested": not args.no_realtime,
        "runs_started": runs,
        "refusals_and_latches": sorted(why),
        "ticks": int(len(period)),
        "ticks_lost_by_this_reader": lost,
        "tick_rate_hz": len(period) / args.seconds,
        "period_error_p50_ms": float(np.percentile(period, 50)),
        "period_error_p99_ms": float(np.percentile(period, 99)),
        "period_error_max_ms": float(period.max()),
        "overruns": int(rows[:, INDEX["overrun"]].sum()),
        "exec_time_p99_ms": float(np.percentile(exec_ms, 99)),
        "ticks_running": int(running.sum()),
        "exec_time_running_p99_ms": float(np.percentile(exec_ms[running], 99)) if running.any() else None,
        # exec_time in a row is the previous tick's computation: a late tick with a short one overslept
        "ticks_in_hold": int((rows[:, INDEX["state"]] == 2).sum()),
        "worst_ticks": [
            {
                "t": float(rows[i, INDEX["t"]]),
                "period_error_ms": float(period[i]),
                "previous_exec_ms": float(rows[i, INDEX["exec_time"]] * 1e3),
                "state": int(rows[i, INDEX["state"]]),
            }
            for i in np.argsort(period)[-5:]
        ],
        "samples_received_by_clients": samples,
        "latency_p50_ms": float(np.percentile(lat, 50)) if lat.size else None,
        "latency_p95_ms": float(np.percentile(lat, 95)) if lat.size else None,
        "goals": GOALS,
    }
    result["meets_goals"] = {
        "period_error_p99": result["period_error_p99_ms"] <= GOALS["period_error_p99_ms"],
        "overruns": result["overruns"] <= GOALS["overruns"],
        "latency_p95": (result["latency_p95_ms"] or 1e9) <= GOALS["latency_p95_ms"],
        "exec_time_p99": result["exec_time_p99_ms"] <= GOALS["exec_time_p99_ms"],
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
