"""How long this machine leaves a real-time sleeper without the CPU: the floor under every loop figure.

    python bench/bench_stalls.py [--seconds 20] [--period-ms 1]

A process at SCHED_FIFO (where permitted) sleeps one period at a time and records how long each sleep
really took. On a rig PC the worst gap is a few milliseconds; on a virtual machine whose host deschedules
its vCPUs it can be a hundred and more, and no setting of pamlab's shortens that: the loop's overruns,
a device watchdog and the stale-read limit all see it.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--period-ms", type=float, default=1.0)
    args = parser.parse_args()
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        scheduler = "SCHED_FIFO 50"
    except (PermissionError, OSError) as exc:
        scheduler = f"default ({exc})"
    period = args.period_ms / 1e3
    gaps = []
    end = time.monotonic() + args.seconds
    last = time.monotonic()
    while last < end:
        time.sleep(period)
        now = time.monotonic()
        gaps.append(now - last)
        last = now
    ms = np.array(gaps) * 1e3
    print(
        json.dumps(
            {
                "scheduler": scheduler,
                "seconds": args.seconds,
                "period_ms": args.period_ms,
                "sleeps": len(ms),
                "gap_ms": {
                    "p50": float(np.percentile(ms, 50)),
                    "p99": float(np.percentile(ms, 99)),
                    "p99.9": float(np.percentile(ms, 99.9)),
                    "max": float(ms.max()),
                },
                "gaps_over_20_ms": int((ms > 20).sum()),
                "gaps_over_50_ms": int((ms > 50).sum()),
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
