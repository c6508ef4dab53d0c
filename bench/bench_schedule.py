"""A payload schedule against the best fixed gains: tuned at 11, 23 and 45 kg, both run at 34 kg.

    python bench/bench_schedule.py [--controller fuzzy] [--side 7]

One grid job (g1 x h, g2 0.6 for fuzzy; k_p x k_i for pid) at the three payloads gives the J optimum at each
(the schedule's knots) and the best fixed gain set over the three (lowest mean J). At 34 kg the schedule's
interpolated gains and the fixed set run beside the same grid at 34 kg, and J (eq 18) is normalised over
that whole set, so the two numbers are comparable (app.tuning.bench.schedule_vs_fixed).
"""

from __future__ import annotations

import argparse

from app.tuning.bench import AXES, schedule_vs_fixed


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--controller", choices=sorted(AXES), default="fuzzy")
    parser.add_argument("--side", type=int, default=7)
    args = parser.parse_args()
    for key, value in schedule_vs_fixed(args.controller, args.side).items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
