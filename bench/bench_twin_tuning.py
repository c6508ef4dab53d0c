"""Tuning on the twin (issue 21): J on the hidden plant of gains tuned on (a) the identified model, (b) the
hidden plant itself, (c) paper-sim, side by side, per hidden plant (seed), with the ratios to (b).

    python bench/bench_twin_tuning.py [--seeds 0,1,2] [--side 13]

Each seed draws a hidden plant (pamcore/identify/hidden.py: `hysteretic` with 8 parameters moved 10-40 %),
records 4 lift-hold-return runs on it (0, 11, 23, 45 kg) and holds out a fifth (34 kg), identifies 10
parameters from the 4, then sweeps the Fig 5 grid (fuzzy, 23 kg, g2 0.6, g1 0.15-1.05 x h 0.2-2.0,
side x side, 25-s runs) on the three plants. Target: J(a)/J(b) <= 1.05 and J(a) < J(c).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pamcore.twin_tuning import tuned_on_twin


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--side", type=int, default=13, help="Fig 5 grid points per axis")
    args = parser.parse_args()
    g1, h = np.linspace(0.15, 1.05, args.side), np.linspace(0.2, 2.0, args.side)
    print(f"Fig 5 grid {args.side} x {args.side}; J on the hidden plant (eq 18 against its own grid)")
    head = f"{'seed':>4} {'J twin':>7} {'J hidden':>8} {'J p-sim':>7} {'twin/hid':>8} {'psim/hid':>8}"
    print(
        head + f" {'(g1, h) twin':>14} {'hidden':>12} {'paper-sim':>12} {'hold-out deg':>12} {'base deg':>8} {'s':>5}"
    )
    for seed in (int(s) for s in args.seeds.split(",")):
        start = time.perf_counter()
        hidden, r = tuned_on_twin(seed, g1, h)
        seconds = time.perf_counter() - start
        fit, q = r.identification.fit, r.ratios
        gains = [f"({a:.3f}, {b:.2f})" for a, b in (r.gains["twin"], r.gains["hidden"], r.gains["paper-sim"])]
        print(
            f"{seed:>4} {r.j['twin']:>7.4f} {r.j['hidden']:>8.4f} {r.j['paper-sim']:>7.4f} {q['twin']:>8.4f} "
            f"{q['paper-sim']:>8.4f} {gains[0]:>14} {gains[1]:>12} {gains[2]:>12} "
            f"{fit['holdout_angle_rms_deg']:>12.3f} {fit['base_holdout_angle_rms_deg']:>8.2f} {seconds:>5.0f}"
        )
        moved = ", ".join(f"{k} x{v:.2f}" for k, v in r.factors.items())
        found = r.identification
        lost = [k for k, ok in found.identifiable.items() if not ok]
        truth = r.true_values(hidden)
        inside = [k for k, iv in found.intervals.items() if iv is not None and iv[0] <= truth[k] <= iv[1]]
        print(f"     moved: {moved}; not identifiable: {lost or 'none'}")
        print(f"     true value in its 95 % interval: {len(inside)} of {len(found.intervals) - len(lost)}", flush=True)


if __name__ == "__main__":
    main()
