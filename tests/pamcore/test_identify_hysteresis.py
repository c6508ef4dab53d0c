"""Identification fits the hysteresis memory's travel (pamcore/identify/, docs/model.md §2.4)."""

import dataclasses

import pytest

from pamcore.controllers import make_controller
from pamcore.identify import PARAMETERS, RecordedRun, identify
from pamcore.plant import hysteretic_plant
from pamcore.sim import simulate
from pamcore.trajectory import lift_hold_return

LIFT = lift_hold_return(
    rest_deg=10.0, hold_deg=60.0, rest_s=1.0, lift_s=2.0, hold_s=1.0, return_s=1.5, final_rest_s=0.5
)


def test_the_travel_of_a_hidden_hysteretic_plant_is_identified_with_the_force_scale():
    # hidden: hysteretic with 6 mm of travel (not 4) and force x 0.9; three runs at 0, 23, 45 kg by three
    # controllers, one held out at 34 kg; the replay carries the memory as the simulator does. Measured:
    # travel 6.016 mm [5.981, 6.051] and force 0.90004, held out 0.108 deg / 2.0 kPa (the sensor noise)
    # against the base's 1.01 deg / 10.6 kPa, 66 replays, 23 s
    assert "hysteresis_travel_m" in PARAMETERS
    hidden = dataclasses.replace(hysteretic_plant(), hysteresis_travel_m=6e-3, muscle_force_scale=0.9)

    def record(payload_kg: float, controller: str, seed: int) -> RecordedRun:
        r = simulate(make_controller(controller), LIFT, payload_kg, plant=hidden, seed=seed)
        return RecordedRun(r.t, r.u, r.theta_measured, r.pressure_measured, r.payload_kg, name=controller)

    runs = [record(0.0, "ff+pid", 1), record(23.0, "pid", 2), record(45.0, "ff+fuzzy", 3)]
    result = identify(
        runs, [record(34.0, "ff+pid", 4)], hysteretic_plant(), ["muscle_force_scale", "hysteresis_travel_m"], starts=1
    ).as_dict()
    assert result["identifiable"] == {"muscle_force_scale": True, "hysteresis_travel_m": True}
    low, high = result["intervals"]["hysteresis_travel_m"]
    assert low <= 6e-3 <= high and high - low < 0.5e-3
    assert result["parameters"]["hysteresis_travel_m"] == pytest.approx(6e-3, rel=0.02)
    low, high = result["intervals"]["muscle_force_scale"]
    assert low <= 0.9 <= high
    fit = result["fit"]
    assert fit["holdout_angle_rms_deg"] < 0.2 and fit["holdout_angle_rms_deg"] < 0.5 * fit["base_holdout_angle_rms_deg"]
