"""A controller at its default gains over drawn plants (issue 23's robustness must-show): friction, damping,
muscle force, inertia and valve flow each within +-20 % of the base plant's, every plant at the paper's
payloads on the default lift-hold-return; prints the worst RMS, the worst cases, and every run that crossed
a supervisor limit (pamcore/robust.py).

    python bench/bench_robust.py [--controller cascade] [--plant paper-sim] [--plants 1000] [--seed 0]
                                 [--payloads 0,11,23,34,45] [--spread 0.2] [--workers 2] [--worst 10]

Figures, not timings (the elapsed time is printed for planning only: it may run on a loaded machine).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.control.shared.safety import Limits
from pamcore.controllers import CONTROLLERS, make_controller
from pamcore.plant import PLANT_PRESETS, plant_preset
from pamcore.robust import FACTORS, TripLimits, draw_factors, drawn_plant, study
from pamcore.trajectory import lift_hold_return


def _limits() -> TripLimits:
    lim = Limits()
    return TripLimits(
        max_speed_deg_s=lim.max_speed_deg_s,
        speed_window_s=lim.speed_window_s,
        following_error_deg=lim.following_error_deg,
        following_error_s=lim.following_error_s,
        angle_min_deg=lim.angle_min_deg,
        angle_max_deg=lim.angle_max_deg,
        pressure_min_pa=lim.pressure_min_pa,
        pressure_max_pa=lim.pressure_max_pa,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", choices=sorted(CONTROLLERS), default="cascade")
    parser.add_argument("--plant", choices=sorted(PLANT_PRESETS), default="paper-sim")
    parser.add_argument("--plants", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--payloads", default="0,11,23,34,45")
    parser.add_argument("--spread", type=float, default=0.2)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--worst", type=int, default=10)
    args = parser.parse_args()
    payloads = [float(v) for v in args.payloads.split(",")]
    factors = draw_factors(args.plants, args.seed, args.spread)
    base = plant_preset(args.plant)
    plants = [drawn_plant(base, row) for row in factors]
    started = time.perf_counter()
    runs = study(
        lambda: make_controller(args.controller),
        plants,
        payloads,
        lift_hold_return(),
        limits=_limits(),
        seed=args.seed,
        workers=args.workers,
    )
    elapsed = time.perf_counter() - started
    rms = np.array([r.rms_error_deg for r in runs])
    speed = np.array([r.peak_speed_deg_s for r in runs])
    print(
        f"{args.controller} on {args.plant} x {args.plants} plants (+-{args.spread:.0%} on {', '.join(FACTORS)}; "
        f"seed {args.seed}) x payloads {args.payloads} kg: {len(runs)} runs in {elapsed:.0f} s"
    )
    print(f"RMS [deg]: worst {rms.max():.2f}, p99 {np.percentile(rms, 99):.2f}, median {np.median(rms):.2f}")
    for m in payloads:
        at = np.array([r.payload_kg == m for r in runs])
        print(f"  {m:4.0f} kg: worst RMS {rms[at].max():.2f}, worst arm speed {speed[at].max():.0f} deg/s")
    tripped = [r for r in runs if r.tripped]
    print(f"runs crossing a supervisor limit: {len(tripped)} of {len(runs)}")
    for r in tripped[: args.worst]:
        print(f"  plant {r.plant_index} at {r.payload_kg:g} kg: {', '.join(r.tripped)}")
    print(f"\nworst {args.worst} by RMS (factors {' / '.join(FACTORS)}):")
    for k in np.argsort(rms)[::-1][: args.worst]:
        r = runs[k]
        f = " / ".join(f"{v:.2f}" for v in factors[r.plant_index])
        print(
            f"  plant {r.plant_index:4d} {r.payload_kg:4.0f} kg: RMS {r.rms_error_deg:.2f} deg, "
            f"arm speed {r.peak_speed_deg_s:.0f} deg/s  ({f})"
        )


if __name__ == "__main__":
    main()
