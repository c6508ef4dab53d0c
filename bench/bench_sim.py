"""Simulation speed: single run, 400-run batch and the ratio to solve_ivp, measured in one run.

python bench/bench_sim.py        (same as `pamlab bench --json`)
"""

import json

from app.bench import run_benchmarks

if __name__ == "__main__":
    print(json.dumps(run_benchmarks(), indent=2))
