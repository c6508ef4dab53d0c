import math

import numpy as np
import pytest

from app.bench import integrate_profile_rk4, integrate_profile_scipy, open_loop_profile, run_benchmarks
from pamcore.plant import Plant
from pamcore.sim import initial_state


def test_plant_rk4_matches_solve_ivp_over_a_25_s_open_loop_profile(plant):
    p = Plant(plant)
    x0 = initial_state(plant, math.radians(20.0), 11.0)
    volts = open_loop_profile()
    ours = integrate_profile_rk4(x0, volts, 500, 1e-3, 11.0, p.packed)
    oracle = integrate_profile_scipy(x0, volts, 11.0, 1e-10, np.array([1e-10, 1e-9, 1e-4]), p)
    assert ours.shape == oracle.shape == (25_001,)
    assert np.ptp(np.degrees(ours)) > 30.0  # the profile exercises the arm
    assert np.max(np.abs(np.degrees(ours - oracle))) < 0.05


def test_bench_reports_its_figures():
    out = run_benchmarks(batch_runs=8)
    for key in ("single_run_ms", "batch_400_s", "solve_ivp_ratio"):
        assert out[key] > 0 and math.isfinite(out[key])
    assert out["batch_runs"] == 8
    assert out["single_run_realtime_factor"] == pytest.approx(25_000 / out["single_run_ms"], rel=1e-9)
