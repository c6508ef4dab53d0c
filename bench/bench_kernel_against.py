"""The scored batch kernel and a single run of this tree against an earlier commit's, side by side in one
process (both loaded, timed interleaved, best and median of the repeats), on one numba thread; in wall
time and in the process's CPU time (what counts on a machine shared with other work).

    python bench/bench_kernel_against.py [--rev a3533ad] [--runs 8] [--repeats 15]

The earlier pamcore is taken with `git archive` into a temporary folder and imported under another name,
so a shared machine's slow spells hit both alike. Also prints the largest score difference of the batch.
"""

from __future__ import annotations

import argparse
import importlib
import re
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def export_pamcore(rev: str, folder: Path) -> str:
    """pamcore at rev, as the package pamcore_<rev> in folder; returns its name."""
    name = "pamcore_" + re.sub(r"\W", "_", rev)
    archive = folder / "pamcore.tar"
    with archive.open("wb") as out:
        subprocess.run(["git", "-C", str(ROOT), "archive", rev, "pamcore"], stdout=out, check=True)
    with tarfile.open(archive) as tar:
        tar.extractall(folder / "src", filter="data")
    (folder / "src" / "pamcore").rename(folder / name)
    for path in (folder / name).rglob("*.py"):
        path.write_text(re.sub(r"\bpamcore\b", name, path.read_text()))
    return name


def cases(package: str, runs: int) -> tuple[Callable[[], np.ndarray], Callable[[], object]]:
    batch = importlib.import_module(f"{package}.batch")
    controllers = importlib.import_module(f"{package}.controllers")
    kernel = importlib.import_module(f"{package}.controllers.kernel")
    plant = importlib.import_module(f"{package}.plant")
    sim = importlib.import_module(f"{package}.sim")
    trajectory = importlib.import_module(f"{package}.trajectory").lift_hold_return()
    fuzzy = controllers.make_controller("fuzzy")
    gains = np.stack([fuzzy.gain_vector.copy() for _ in range(runs)])
    gains[:, kernel.G_G1] = np.linspace(0.3, 0.7, runs)
    gains[:, kernel.G_H] = np.linspace(0.4, 1.2, runs)
    args = (fuzzy.kind, fuzzy.model_vector, gains, [plant.default_plant()], np.zeros(runs, int))
    single = controllers.make_controller("ff+fuzzy")
    return (
        lambda: batch.score_runs(*args, np.full(runs, 23.0), trajectory),
        lambda: sim.simulate(single, trajectory, 23.0),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rev", default="a3533ad", help="the earlier commit (default: before the faster kernel)")
    parser.add_argument("--runs", type=int, default=8, help="25-s fuzzy runs per batch")
    parser.add_argument("--repeats", type=int, default=15)
    args = parser.parse_args()
    numba.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        old = export_pamcore(args.rev, Path(tmp))
        sys.path.insert(0, tmp)
        packages = {args.rev: old, "this tree": "pamcore"}
        loaded = {label: cases(pkg, args.runs) for label, pkg in packages.items()}
        scores = {}
        for label, (batch, single) in loaded.items():  # the first calls load or compile the kernels
            single()
            scores[label] = batch()
        times: dict[tuple[str, str, str], list[float]] = {}
        for _ in range(args.repeats):
            for label, (batch, single) in loaded.items():
                for kind, fn in (("batch", batch), ("single", single)):
                    start, start_cpu = time.perf_counter(), time.process_time()
                    fn()
                    times.setdefault((label, kind, "wall"), []).append(time.perf_counter() - start)
                    times.setdefault((label, kind, "cpu"), []).append(time.process_time() - start_cpu)
    # wall time is what a user waits; on a loaded machine the process's CPU time (the one numba thread's
    # and the caller's) is what the code costs, without the time it spent waiting for a core
    for clock in ("wall", "cpu"):
        print(f"one numba thread, {clock} time; best and median of {args.repeats}, interleaved")
        print(f"{'':>12} {'batch ms/run':>14} {'(median)':>9} {'single ff+fuzzy ms':>19} {'(median)':>9}")
        for label in packages:
            b = [t / args.runs * 1e3 for t in times[(label, "batch", clock)]]
            s = [t * 1e3 for t in times[(label, "single", clock)]]
            mid_b, mid_s = statistics.median(b), statistics.median(s)
            print(f"{label:>12} {min(b):>14.2f} {mid_b:>9.2f} {min(s):>19.2f} {mid_s:>9.2f}")
        old_b, new_b = (min(times[(label, "batch", clock)]) for label in packages)
        old_s, new_s = (min(times[(label, "single", clock)]) for label in packages)
        print(f"speed-up ({clock}): batch {old_b / new_b:.2f}x, single run {old_s / new_s:.2f}x")
    before, after = scores.values()
    print(f"largest score difference (nu, omega, RMS, max error): {float(np.max(np.abs(before - after))):.3g}")


if __name__ == "__main__":
    main()
