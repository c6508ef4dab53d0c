"""Tuning throughput on Dask: points/s of the same job on a local cluster of 1 and of 2 worker processes,
side by side, measured in this one run; optionally the paper's Fig 5 job against the report's grid, and
the 10 000-run robust study.

    python bench/bench_tuning.py [--side 21] [--workers 1,2] [--check-fig5] [--robust]

Each cluster is started (and its workers' kernels loaded) before its clock starts; the figures are the
job alone: chunks out, scores back, eq 18 and the summary. Targets (issue 10): the Fig 5 job (21 x 21)
within 5 s and the robust study (25 candidates x 4 payloads x 100 draws) within 60 s on 2 cores.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from app.schemas.tuning import TuningSpec
from app.tuning import jobs
from app.tuning.bench import fig5_spec
from app.tuning.cluster import ClusterConfig, close, connect
from app.tuning.spec import plan
from app.tuning.work import DaskExecutor

ROBUST = {
    "kind": "robust",
    "controller": "fuzzy",
    "gains": [
        {"name": "g1", "low": 0.3, "high": 0.7, "points": 5},
        {"name": "h", "low": 0.4, "high": 1.2, "points": 5},
    ],
    "fixed_gains": {"g2": 0.6},
    "payloads_kg": [11.0, 23.0, 34.0, 45.0],
    "draws": 100,
}


def timed_job(spec: TuningSpec, workers: int) -> tuple[float, dict]:
    client, cluster = connect(ClusterConfig(workers=workers))
    try:
        checked = plan(spec)
        start = time.perf_counter()
        result = jobs.run(checked, DaskExecutor(client))
        return time.perf_counter() - start, result
    finally:
        close(client, cluster)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--side", type=int, default=21, help="Fig 5 grid points per axis")
    parser.add_argument("--workers", default="1,2")
    parser.add_argument("--check-fig5", action="store_true", help="compare the job's optima with the report's grid")
    parser.add_argument("--robust", action="store_true", help="also time the 10 000-run robust study on 2 workers")
    args = parser.parse_args()
    spec = fig5_spec(args.side)
    runs = args.side**2
    print(f"Fig 5 job: fuzzy, 23 kg, g2 0.6, {args.side} x {args.side} g1 x h, 25-s runs ({runs} runs)")
    print(f"{'workers':>8} {'seconds':>9} {'points/s':>9}")
    results = {}
    for w in (int(x) for x in args.workers.split(",")):
        seconds, results[w] = timed_job(spec, w)
        print(f"{w:>8} {seconds:>9.2f} {runs / seconds:>9.1f}")
    first = next(iter(results.values()))
    best = first["per_payload"][0]["best"]
    print(
        "J optimum:", best["j"]["gains"], " nu optimum:", best["nu"]["gains"], " omega optimum:", best["omega"]["gains"]
    )
    same = all(r["per_payload"][0]["maps"] == first["per_payload"][0]["maps"] for r in results.values())
    print("identical results across worker counts:", same)
    if args.check_fig5:
        from app.report.study import fuzzy_grid

        checked = plan(spec)
        grid = fuzzy_grid("paper-sim", checked.axes["g1"], checked.axes["h"])
        print("report grid J optimum (g1, h):", grid.best("j"))
        print("max |J job - J report|:", float(np.max(np.abs(np.array(first["per_payload"][0]["maps"]["j"]) - grid.j))))
    if args.robust:
        robust = TuningSpec.model_validate(ROBUST)
        seconds, result = timed_job(robust, 2)
        n = result["runs"]
        print(f"robust study: {n} runs in {seconds:.1f} s on 2 workers ({n / seconds:.1f} runs/s)")
        print("best mean J:", result["best_mean"], " best worst-case J:", result["best_worst_case"])


if __name__ == "__main__":
    main()
