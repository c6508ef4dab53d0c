"""Soak: the service under a rig PC's ordinary load, counting the trips nobody asked for.

    python bench/bench_soak.py [--seconds 600] [--clients 10] [--poll-hz 50] [--hogs 2] [--no-browser]

Runs lift-hold-return cycles for the whole time while N WebSocket clients read at 50 Hz, status is polled
P times a second, a headless Chromium watches the panel, and H busy processes keep the cores busy. Takes
no action that trips the arm, so every HOLD/FAULT/ESTOP entered is a nuisance trip: it prints each one
with its reason, then the loop's period error p50/p99/max and overruns from every tick of the ring.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import time

import httpx
import numpy as np
from loadgen import browser_on_panel, cpu_hogs, poll_status, websocket_clients
from service import Service, lift_run, service

from app.control.shared.ring import INDEX, TelemetryRing
from app.control.shared.safety import LATCHED


async def _runs(svc: Service, seconds: float) -> tuple[int, int]:
    started = completed = 0
    async with httpx.AsyncClient(base_url=svc.base, headers=svc.headers) as http:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            status = (await http.get("/api/status")).json()
            if status["state"] == "IDLE":
                r = await http.post("/api/runs", json=lift_run("ff+fuzzy", 23.0))
                started += r.status_code == 201
            await asyncio.sleep(1.0)
        runs = (await http.get("/api/runs", params={"limit": 500})).json()["items"]
        completed = sum(r["status"] == "completed" for r in runs)
    return started, completed


async def _ring(ring: TelemetryRing, seconds: float, parts: list[np.ndarray]) -> int:
    lost = 0
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        batch = ring.read_new()
        parts.append(batch.rows)
        lost += batch.dropped
        await asyncio.sleep(0.5)
    return lost


async def _soak(svc: Service, args: argparse.Namespace, ring: TelemetryRing) -> dict[str, object]:
    parts: list[np.ndarray] = []
    runs, lost, received, polls = await asyncio.gather(
        _runs(svc, args.seconds),
        _ring(ring, args.seconds, parts),
        websocket_clients(svc, args.clients, args.seconds),
        poll_status(svc, args.poll_hz, args.seconds),
    )
    rows = np.concatenate(parts)
    state = rows[:, INDEX["state"]].astype(int)
    entered = np.nonzero(np.isin(state[1:], [int(s) for s in LATCHED]) & (state[1:] != state[:-1]))[0] + 1
    period = np.abs(rows[:, INDEX["period_error"]]) * 1e3
    return {
        "runs_started_completed": runs,
        "ticks": len(rows),
        "ticks_lost_by_this_reader": lost,
        "samples_received_by_ws_clients": received,
        "status_polls": polls,
        "latched_entries": len(entered),
        "period_error_ms": {
            "p50": float(np.percentile(period, 50)),
            "p99": float(np.percentile(period, 99)),
            "max": float(period.max()),
        },
        "overruns": int(rows[:, INDEX["overrun"]].sum()),
        "exec_time_p99_ms": float(np.percentile(rows[:, INDEX["exec_time"]], 99) * 1e3),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=600.0)
    parser.add_argument("--clients", type=int, default=10)
    parser.add_argument("--poll-hz", type=float, default=50.0)
    parser.add_argument("--hogs", type=int, default=2)
    parser.add_argument("--no-browser", action="store_true")
    args = parser.parse_args()
    with service() as svc, cpu_hogs(args.hogs):
        ring = TelemetryRing(svc.status()["telemetry_ring"])
        ring.read_new()
        browser = contextlib.nullcontext() if args.no_browser else browser_on_panel(svc)
        with browser:
            result = asyncio.run(_soak(svc, args, ring))
        ring.close()
        # every trip with its recorded reason, from the service's own record
        events = httpx.get(f"{svc.base}/api/runs", headers=svc.headers, params={"limit": 500}).json()["items"]
        reasons = [
            e["data"].get("reason")
            for run in events
            for e in httpx.get(f"{svc.base}/api/runs/{run['id']}", headers=svc.headers).json()["events"]
            if e["kind"] == "state" and e["data"].get("new") in ("HOLD", "FAULT", "ESTOP")
        ]
        result["trips_in_runs"] = reasons
        result["final_state"] = svc.status()["state"]
    result["load"] = {
        "seconds": args.seconds,
        "websocket_clients": args.clients,
        "status_polls_per_s": args.poll_hz,
        "cpu_hogs": args.hogs,
        "browser": not args.no_browser,
    }
    result["nuisance_trips"] = result["latched_entries"]
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
