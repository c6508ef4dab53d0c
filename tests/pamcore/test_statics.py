import math

import pytest

from pamcore.statics import fill_time, hold_pressure, holding_point, max_payload

# docs/model.md §6 check 1: P_req [MPa] at 30, 60, 90, 100 deg
CHECK1 = {
    0: (0.052, 0.093, 0.140, 0.161),
    11: (0.110, 0.185, 0.268, 0.306),
    23: (0.173, 0.284, 0.407, 0.464),
    34: (0.231, 0.376, 0.535, 0.609),
    45: (0.289, 0.467, 0.663, 0.754),
}


def test_holding_45_kg_at_90_deg_needs_0_663_mpa(model):
    assert hold_pressure(model, math.radians(90), 45.0) == pytest.approx(0.663e6, rel=0.02)


@pytest.mark.parametrize("payload", sorted(CHECK1))
def test_required_pressure_table(model, payload):
    for angle, expected in zip((30, 60, 90, 100), CHECK1[payload], strict=True):
        assert hold_pressure(model, math.radians(angle), payload) / 1e6 == pytest.approx(expected, abs=0.0011)


def test_largest_payload_at_90_deg(model):
    assert max_payload(model, math.radians(90)) == pytest.approx(59.0, rel=0.03)


def test_contraction_at_100_deg(model):
    point = holding_point(model, math.radians(100), 0.0)
    assert point.contraction_ratio * 100 == pytest.approx(17.4, abs=0.5)


@pytest.mark.parametrize("angle, t63_ms", [(0, 126), (45, 189), (90, 260)])
def test_full_open_fill_time_constant(model, angle, t63_ms):
    assert fill_time(model, math.radians(angle), 5.0, 0.0, 0.83e6) * 1e3 == pytest.approx(t63_ms, rel=0.10)


@pytest.mark.parametrize("angle, t63_ms", [(0, 242), (90, 500)])
def test_full_open_vent_time_constant(model, angle, t63_ms):
    assert fill_time(model, math.radians(angle), -5.0, 0.6e6, 0.0) * 1e3 == pytest.approx(t63_ms, rel=0.10)


def test_small_command_is_about_six_times_slower(model):
    assert fill_time(model, 0.0, 1.0, 0.0, 0.83e6) * 1e3 == pytest.approx(740, rel=0.10)


def test_plant_needs_more_pressure_than_the_model(model, plant):
    # weaker muscle and the low-pressure deficit
    for angle in (10, 45, 90):
        assert hold_pressure(plant, math.radians(angle), 23.0) > hold_pressure(model, math.radians(angle), 23.0)
