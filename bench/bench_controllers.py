"""Every controller at its default gains x the paper's payloads, side by side: RMS error, omega and the
hold's peak-to-peak, on the default lift-hold-return (docs/model.md §2.2 and §9).

    python bench/bench_controllers.py [--plant all|paper-sim|rig-like|hysteretic] [--seed 0]
                                      [--extra-delay-ms 0] [--json]

(all, the default: one table per plant preset, the hysteretic one included.) --extra-delay-ms adds dead
time the controllers' model does not know to each plant's valve delay, as a Modbus link's transaction does.

Scored as `pamlab simulate` scores a run: RMS and omega on the measured angle (omega on its 5-Hz
zero-phase low-pass); the hold's peak-to-peak over its last 3 s on the true angle (the sensor alone reads
0.15-deg steps and 0.1 deg of noise). Figures, not timings: it may run on a loaded machine.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from pamcore.controllers import CONTROLLERS, make_controller
from pamcore.metrics import CURVATURE_CUTOFF_HZ, score_batch
from pamcore.plant import PLANT_PRESETS, plant_preset
from pamcore.sim import simulate_batch
from pamcore.trajectory import lift_hold_return

PAYLOADS_KG = (0.0, 11.0, 23.0, 34.0, 45.0)
HOLD_WINDOW_S = 3.0


def table(plant_name: str, seed: int = 0, extra_delay_s: float = 0.0) -> dict[str, dict[str, list[float]]]:
    trajectory = lift_hold_return()
    plant = plant_preset(plant_name)
    plant = dataclasses.replace(plant, valve_delay_s=plant.valve_delay_s + extra_delay_s)
    end = int(round(trajectory.phase("hold").end_s / 1e-3))
    start = end - int(round(HOLD_WINDOW_S / 1e-3))
    out: dict[str, dict[str, list[float]]] = {}
    for name in CONTROLLERS:
        controller = make_controller(name)
        runs = simulate_batch(controller, [controller.gains], list(PAYLOADS_KG), trajectory, plant=plant, seed=seed)
        scores = score_batch(runs.t, runs.theta_desired, runs.theta_measured, trajectory.phases, CURVATURE_CUTOFF_HZ)
        out[name] = {
            "rms_error_deg": [float(v) for v in scores.rms_error_deg],
            "omega": [float(v) for v in scores.omega],
            "hold_peak_to_peak_deg": [float(v) for v in np.degrees(np.ptp(runs.theta[:, start:end], axis=1))],
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--plant", choices=["all", *sorted(PLANT_PRESETS)], default="all")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--extra-delay-ms", type=float, default=0.0, help="dead time added to the plant's valve")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if not 0.0 <= args.extra_delay_ms <= 50.0:
        parser.error("--extra-delay-ms: must be 0-50")
    plants = list(PLANT_PRESETS) if args.plant == "all" else [args.plant]
    results = {plant: table(plant, args.seed, args.extra_delay_ms / 1e3) for plant in plants}
    if args.json:
        print(json.dumps({"payloads_kg": PAYLOADS_KG, "plants": results}, indent=2))
        return
    for plant, result in results.items():
        extra = f", valve delay + {args.extra_delay_ms:g} ms" if args.extra_delay_ms else ""
        print(f"\nplant {plant}{extra}, default gains, lift-hold-return 10-80-10 deg, seed {args.seed}")
        for label, key, fmt in (
            ("RMS error [deg]", "rms_error_deg", "{:7.2f}"),
            ("omega", "omega", "{:7.2f}"),
            (f"hold peak-to-peak, last {HOLD_WINDOW_S:g} s [deg]", "hold_peak_to_peak_deg", "{:7.2f}"),
        ):
            print(f"\n{label}")
            print(f"{'kg':>10}" + "".join(f"{m:7.0f}" for m in PAYLOADS_KG))
            for name, figures in result.items():
                print(f"{name:>10}" + "".join(fmt.format(v) for v in figures[key]))


if __name__ == "__main__":
    main()
