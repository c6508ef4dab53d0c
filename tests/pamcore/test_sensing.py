import dataclasses
import math

import numpy as np

from pamcore.plant import default_plant
from pamcore.sensing import SENSE_STEPS_PER_RAD, sense, sensor_vector


def test_the_angle_sensor_rounds_to_its_quantum_as_dividing_would():
    # the tick multiplies by 1 / quantum; dividing is the oracle, away from exact halves of a quantum
    plant = default_plant()
    sensors = sensor_vector(plant)
    quantum = math.radians(plant.angle_quantum_deg)
    assert sensors[SENSE_STEPS_PER_RAD] == 1.0 / quantum
    angles = np.random.default_rng(3).uniform(-0.2, 2.0, 20_000)
    steps = angles / quantum
    clear = np.abs(steps - np.floor(steps) - 0.5) > 1e-9
    measured = np.array([sense(a, 2e5, 0.0, 0.0, sensors)[0] for a in angles])
    np.testing.assert_array_equal(measured[clear], np.round(steps[clear]) * quantum)
    assert np.all(np.abs(measured - angles) <= 0.5 * quantum * (1 + 1e-12))


def test_without_a_quantum_the_angle_passes_through_with_its_noise():
    plant = dataclasses.replace(default_plant(), angle_quantum_deg=0.0)
    sensors = sensor_vector(plant)
    assert sensors[SENSE_STEPS_PER_RAD] == 0.0
    theta_m, p_m = sense(0.7, 3e5, 1.5, -2.0, sensors)
    assert theta_m == 0.7 + math.radians(plant.angle_noise_deg) * 1.5
    assert p_m == 3e5 - plant.valve.atmosphere_pa - 2.0 * plant.pressure_noise_pa
