"""What admission by simulation costs a run's start (app/services/admission.py), and how much its predicted
peak speed moves with the sensor-noise realisation (the margin over the motion limit, docs/admission.md).

python bench/bench_admission.py [--repeats N] [--plant paper-sim|rig-like] [--seeds K]

Prints, per trajectory and control rate, the median and the largest time of one admission over N repeats
(after one warm run), for each controller; then, with --seeds, the spread of the predicted peak speed
over K noise seeds for runs near the limit.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from app.schemas.motion import LiftHoldReturnSpec, PlannedSpec, StepsSpec
from app.services.admission import Admission, window_speed
from pamcore.controllers import make_controller
from pamcore.plant import plant_preset
from pamcore.sim import simulate

CONTROLLERS = ("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy")


def _trajectories() -> dict[str, object]:
    return {
        "lift-hold-return 25 s": LiftHoldReturnSpec().to_pamcore(),
        "planned 23 kg 8 deg/s (31 s)": PlannedSpec(payload_kg=23.0, max_rate_deg_s=8.0).to_pamcore(),
        "steps 120 s": StepsSpec(
            initial_angle_deg=10.0,
            steps=[{"time_s": 10.0 * k + 1.0, "angle_deg": 20.0 + 5.0 * k} for k in range(11)],  # type: ignore[misc]
            duration_s=120.0,
            ramp_s=2.0,
        ).to_pamcore(),
    }


def bench_cost(plant: str, repeats: int) -> None:
    print(f"admission cost on {plant} [ms]: median / max of {repeats}")
    for rate_hz in (1000.0, 500.0):
        admission = Admission(plant_preset(plant), plant, 1.0 / rate_hz)
        for name, trajectory in _trajectories().items():
            row = []
            for controller in CONTROLLERS:
                admission.predict(controller, {}, trajectory, 23.0)  # type: ignore[arg-type]  # compiled, warm
                times = []
                for _ in range(repeats):
                    started = time.perf_counter()
                    admission.predict(controller, {}, trajectory, 23.0)  # type: ignore[arg-type]
                    times.append((time.perf_counter() - started) * 1e3)
                row.append(f"{controller} {statistics.median(times):5.1f}/{max(times):5.1f}")
            print(f"  {rate_hz:5.0f} Hz  {name:30s} " + "  ".join(row))


def bench_seeds(plant: str, seeds: int) -> None:
    print(f"predicted peak speed over {seeds} noise seeds on {plant} [deg/s]: min .. max (spread)")
    params = plant_preset(plant)
    cases: list[tuple[str, float, LiftHoldReturnSpec | PlannedSpec]] = [
        ("ff+pid", 23.0, LiftHoldReturnSpec(lift_s=8.0, return_s=8.0)),
        ("ff+fuzzy", 45.0, LiftHoldReturnSpec()),
        ("ff+fuzzy", 23.0, LiftHoldReturnSpec(lift_s=6.0, return_s=6.0)),
        ("pid", 45.0, LiftHoldReturnSpec(lift_s=10.0, return_s=10.0)),
        ("ff+pid", 23.0, PlannedSpec(payload_kg=23.0, max_rate_deg_s=10.0)),
    ]
    for controller, payload, spec in cases:
        peaks = []
        for seed in range(seeds):
            run = simulate(make_controller(controller), spec.to_pamcore(), payload, plant=params, seed=seed)
            peaks.append(float(np.degrees(np.max(window_speed(run.theta, run.dt)))))
        print(
            f"  {controller:9s} {payload:4.0f} kg {spec.kind:17s} "
            f"{min(peaks):5.1f} .. {max(peaks):5.1f} ({max(peaks) - min(peaks):.1f})"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--plant", default="paper-sim", choices=("paper-sim", "rig-like"))
    parser.add_argument("--seeds", type=int, default=0)
    args = parser.parse_args()
    bench_cost(args.plant, args.repeats)
    if args.seeds:
        bench_seeds(args.plant, args.seeds)


if __name__ == "__main__":
    main()
