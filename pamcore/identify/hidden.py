"""Hidden plants: the arm a fit has to find, for identification's and the twin's must-shows (issue 21,
docs/identification.md §2 "Measured" and §3 "Tuning on the twin"). The `hysteretic` preset (paper-sim with
the hysteresis memory on) with eight parameters each moved 10-40 % and the dead time moved to another
whole tick, drawn from a seed, with the true values a fit should find. The one generator of them: the
tests, pamcore/twin_tuning.py, app/report/twin_vs_rig.py, bench/bench_identify.py and
bench/bench_twin_tuning.py all draw here. Pure numerics: the runs are recorded on them through the
simulator or the rig emulator (`--plant-file`, the overrides of pamcore.plant_file)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pamcore.identify.parameters import DEFAULT_PARAMETERS, PARAMETERS, parameter_values, plant_for
from pamcore.plant import PlantParams, default_plant, hysteretic_plant

# what the fit of a hysteretic plant searches: the nine of DEFAULT_PARAMETERS and the memory's travel
HYSTERETIC_PARAMETERS = (*DEFAULT_PARAMETERS, "hysteresis_travel_m")
# moved by 10-40 % each (the payload offset stays 0: the runs' payloads are what the rig had)
CHANGED = (
    "viscous_damping_nms",
    "coulomb_friction_nm",
    "muscle_force_scale",
    "low_pressure_deficit_pa",
    "valve_discharge_scale",
    "valve_dead_band_v",
    "inertia_scale",
    "hysteresis_travel_m",
)
# paper-sim's 6 ms moved 17-33 % to a whole number of 1-ms ticks (the simulator's delay is whole ticks)
DEAD_TIMES_S = (4e-3, 5e-3, 7e-3, 8e-3)
SMALLEST_MOVE, LARGEST_MOVE = 0.1, 0.4


@dataclass(frozen=True)
class HiddenPlant:
    plant: PlantParams
    truth: dict[str, float]  # HYSTERETIC_PARAMETERS' values in plant (relative to the hysteretic preset)
    factors: dict[str, float]  # each moved parameter's value over the hysteretic preset's


def hidden_plant(seed: int, dead_times_s: Sequence[float] = DEAD_TIMES_S) -> HiddenPlant:
    """The `hysteretic` preset with each of CHANGED scaled by 1 +- U(0.1, 0.4) and the dead time one of
    dead_times_s (left alone when empty), seeded. A move's direction is drawn only where both stay inside
    identification's range (pamcore/identify/parameters.py); otherwise it is the one that does (the valve's
    flow: down, paper-sim's discharge coefficient being near its ceiling)."""
    base = hysteretic_plant()
    rng = np.random.default_rng(seed)
    truth = parameter_values(base, base, HYSTERETIC_PARAMETERS)
    factors = {}
    for name in CHANGED:
        low, high = PARAMETERS[name].bounds(base)
        up_fits = truth[name] * (1.0 + LARGEST_MOVE) <= high
        down_fits = truth[name] * (1.0 - LARGEST_MOVE) >= low
        # no draw for a direction that was never in question: the others' draws stay where they were
        sign = float(rng.choice((-1.0, 1.0))) if up_fits and down_fits else (1.0 if up_fits else -1.0)
        factors[name] = 1.0 + sign * float(rng.uniform(SMALLEST_MOVE, LARGEST_MOVE))
        truth[name] *= factors[name]
    if dead_times_s:
        dead_time_s = float(rng.choice(np.asarray(dead_times_s, dtype=float)))
        factors["dead_time_s"] = dead_time_s / truth["dead_time_s"]
        truth["dead_time_s"] = dead_time_s
    return HiddenPlant(plant_for(base, truth), truth, factors)


def changed_from_paper_sim(plant: PlantParams) -> dict[str, float]:
    """Each HYSTERETIC_PARAMETERS value of plant as a fraction of paper-sim's (the travel: of the hysteretic
    preset's, paper-sim having none), for the must-show's 'at least six moved by 10-40 %'."""
    paper, hysteretic = default_plant(), hysteretic_plant()
    out = {}
    for name in HYSTERETIC_PARAMETERS:
        reference = hysteretic if name == "hysteresis_travel_m" else paper
        ref = parameter_values(reference, reference, [name])[name]
        if ref != 0.0:
            out[name] = parameter_values(plant, hysteretic, [name])[name] / ref - 1.0
    return out
