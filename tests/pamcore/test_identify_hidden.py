"""The one generator of hidden plants (pamcore/identify/hidden.py), which identification's tests and
benches and the twin's tuning check (pamcore/twin_tuning.py) all draw from."""

import pytest

from pamcore.identify import PARAMETERS
from pamcore.identify.hidden import CHANGED, DEAD_TIMES_S, HYSTERETIC_PARAMETERS, hidden_plant
from pamcore.plant import hysteretic_plant


@pytest.mark.parametrize("dead_times_s", [DEAD_TIMES_S, ()])
def test_a_hidden_plant_moves_every_named_parameter_by_10_to_40_percent_inside_the_ranges(dead_times_s):
    base = hysteretic_plant()
    for seed in range(5):
        drawn = hidden_plant(seed, dead_times_s)
        assert drawn.plant.has_memory
        assert set(drawn.factors) == set(CHANGED) | ({"dead_time_s"} if dead_times_s else set())
        for name, factor in drawn.factors.items():
            assert 0.1 <= abs(factor - 1.0) <= 0.4, (seed, name, factor)
            low, high = PARAMETERS[name].bounds(base)
            value = PARAMETERS[name].get(drawn.plant, base)
            assert low <= value <= high
            assert value == pytest.approx(PARAMETERS[name].get(base, base) * factor, rel=1e-9)
            assert drawn.truth[name] == pytest.approx(value, rel=1e-12)
        assert set(drawn.truth) == set(HYSTERETIC_PARAMETERS)
        expected_dead_time_s = drawn.truth["dead_time_s"] if dead_times_s else base.valve_delay_s
        assert drawn.plant.valve_delay_s == expected_dead_time_s
        assert (drawn.truth["dead_time_s"] in dead_times_s) if dead_times_s else "dead_time_s" not in drawn.factors
    assert hidden_plant(1).factors != hidden_plant(2).factors


def test_leaving_the_dead_time_alone_moves_the_others_as_the_full_draw_does():
    # the dead time is drawn last, so a twin's plant (dead time untouched) is identification's of the
    # same seed but for it
    for seed in range(3):
        full, without = hidden_plant(seed), hidden_plant(seed, dead_times_s=())
        assert {k: v for k, v in full.factors.items() if k != "dead_time_s"} == without.factors


def test_seed_1_is_the_plant_the_documented_figures_were_measured_on():
    # docs/identification.md §2: hidden_plant(1), eight parameters moved 11-39 %, dead time 8 ms; the
    # valve's flow only down (up would leave its range)
    drawn = hidden_plant(1)
    moves = [abs(drawn.factors[n] - 1.0) for n in CHANGED]
    assert min(moves) == pytest.approx(0.11, abs=0.005) and max(moves) == pytest.approx(0.39, abs=0.005)
    assert drawn.truth["dead_time_s"] == 8e-3
    assert all(hidden_plant(seed).factors["valve_discharge_scale"] < 1.0 for seed in range(10))
