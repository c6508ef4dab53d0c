"""Robustness over drawn plants (pamcore/robust.py): the draws, the supervisor-limit check, and the cascade
on a fixed seeded sample of 40 plants (bench/bench_robust.py runs the issue's 1 000)."""

import math

import numpy as np
import pytest

from pamcore.controllers import make_controller
from pamcore.plant import plant_preset
from pamcore.robust import FACTORS, TripLimits, draw_factors, drawn_plant, study, trips
from pamcore.trajectory import lift_hold_return

DT = 1e-3


def test_draws_are_within_the_spread_and_extend_with_the_count():
    small, large = draw_factors(10, 3), draw_factors(40, 3)
    assert large.shape == (40, len(FACTORS))
    assert np.array_equal(large[:10], small)
    assert large.min() >= 0.8 and large.max() <= 1.2
    assert large.min() < 0.83 and large.max() > 1.17  # the range is used, not a sliver of it


def test_a_drawn_plant_scales_the_five_from_the_base():
    base = plant_preset("paper-sim")
    p = drawn_plant(base, [1.1, 0.9, 1.2, 0.8, 1.05])
    assert p.arm.coulomb_nm == pytest.approx(base.arm.coulomb_nm * 1.1)
    assert p.arm.viscous_nms == pytest.approx(base.arm.viscous_nms * 0.9)
    assert p.muscle_force_scale == pytest.approx(base.muscle_force_scale * 1.2)
    assert p.inertia_scale == pytest.approx(base.inertia_scale * 0.8)
    assert p.valve.max_area_m2 == pytest.approx(base.valve.max_area_m2 * 1.05)


def test_the_limit_check_sees_each_limit():
    t = np.arange(0.0, 5.0, DT)
    still = np.full_like(t, math.radians(40.0))
    pressure = np.full_like(t, 3e5)
    limits = TripLimits()
    assert trips(t, still, still, pressure, limits) == []
    fast = np.radians(40.0 + 100.0 * np.clip(t - 1.0, 0.0, 0.3))  # 100 deg/s for 0.3 s
    assert trips(t, fast, fast, pressure, limits) == ["over-speed"]
    ahead = still + math.radians(50.0)
    assert trips(t, np.where((t > 1.0) & (t < 4.0), ahead, still), still, pressure, limits) == ["following error"]
    assert trips(t, np.where(t > 3.5, ahead, still), still, pressure, limits) == []  # 1.5 s: under the 2 s
    assert trips(t, still, still, pressure * 4.0, limits) == ["pressure range"]
    assert trips(t, still, still + math.radians(70.0), pressure, limits)[-1] == "angle range"


def test_the_cascade_over_40_drawn_plants_stays_within_2_deg_rms_and_trips_nothing():
    plants = [drawn_plant(plant_preset("paper-sim"), row) for row in draw_factors(40, 0)]
    runs = study(lambda: make_controller("cascade"), plants, [0.0, 45.0], lift_hold_return(), workers=2)
    rms = np.array([r.rms_error_deg for r in runs])
    # the bound; the 1 000 plants of bench/bench_robust.py: docs/model.md section 9
    assert rms.max() <= 2.0, rms.max()
    assert [r for r in runs if r.tripped] == []
