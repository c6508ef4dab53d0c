"""Hidden plants for identification's must-show (issue 21, docs/identification.md §2 "Measured"): paper-sim
with eight parameters each moved 10-40 % and the hysteresis model (memory) on, drawn from a seed, with the
true values a fit should find. Pure numerics: the tests and bench/bench_identify.py record runs on them
through the simulator or the rig emulator (`--plant-file`, the overrides of pamcore.plant_file)."""

from __future__ import annotations

import numpy as np

from pamcore.identify.parameters import DEFAULT_PARAMETERS, parameter_values, plant_for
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


def hidden_plant(seed: int) -> tuple[PlantParams, dict[str, float]]:
    """(plant, truth): paper-sim with the memory on (the `hysteretic` preset's 4 mm, 4 elements) and CHANGED
    each moved by a factor 1 +- U(0.1, 0.4) (the valve's flow only down: paper-sim's discharge coefficient
    is near its ceiling), the dead time one of DEAD_TIMES_S; truth holds HYSTERETIC_PARAMETERS' values."""
    base = hysteretic_plant()
    rng = np.random.default_rng(seed)
    truth = parameter_values(base, base, HYSTERETIC_PARAMETERS)
    for name in CHANGED:
        sign = -1.0 if name == "valve_discharge_scale" else float(rng.choice((-1.0, 1.0)))
        truth[name] *= 1.0 + sign * float(rng.uniform(0.1, 0.4))
    truth["dead_time_s"] = float(rng.choice(DEAD_TIMES_S))
    return plant_for(base, truth), truth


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
