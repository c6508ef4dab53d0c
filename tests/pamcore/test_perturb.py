import numpy as np
import pytest

from pamcore.params import ParameterError
from pamcore.perturb import PERTURBED, PerturbationRanges, draw_values, perturbed_plants
from pamcore.plant import default_plant


def test_draws_are_seeded_inside_their_ranges_and_extend():
    ranges = PerturbationRanges()
    a = draw_values(ranges, 200, seed=7)
    assert np.array_equal(a[:50], draw_values(ranges, 50, seed=7))
    assert not np.array_equal(a, draw_values(ranges, 200, seed=8))
    for j, name in enumerate(PERTURBED):
        low, high = getattr(ranges, name)
        assert low <= a[:, j].min() and a[:, j].max() <= high
        # uniform: the mean of 200 draws is within 4 standard errors of the centre
        assert abs(a[:, j].mean() - (low + high) / 2) < 4 * (high - low) / np.sqrt(12 * 200)


def test_plants_carry_the_drawn_values():
    values = np.array([[0.9, 1.2, 1.1, 50e3]])
    (plant,) = perturbed_plants(default_plant(), values)
    assert (plant.muscle_force_scale, plant.friction_scale, plant.inertia_scale) == (0.9, 1.2, 1.1)
    assert plant.low_pressure_deficit_pa == 50e3
    assert plant.valve_delay_s == default_plant().valve_delay_s


def test_a_fixed_range_keeps_the_value_and_a_range_outside_the_bounds_is_refused():
    fixed = PerturbationRanges(inertia_scale=(1.0, 1.0))
    assert np.all(draw_values(fixed, 5, 0)[:, PERTURBED.index("inertia_scale")] == 1.0)
    with pytest.raises(ParameterError, match="friction_scale"):
        PerturbationRanges(friction_scale=(0.1, 1.0))
    with pytest.raises(ParameterError, match="low <= high"):
        PerturbationRanges(inertia_scale=(1.2, 1.0))
