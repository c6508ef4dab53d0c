"""Gains tuned on an identified twin work on the hidden plant it was identified from (pamcore/twin_tuning.py,
issue 21); the full grid and several seeds are in bench/bench_twin_tuning.py."""

import numpy as np
import pytest

from pamcore.identify.hidden import CHANGED
from pamcore.plant import hysteretic_plant
from pamcore.trajectory import lift_hold_return
from pamcore.twin_tuning import fig5_grid, tuned_on_twin

# short on purpose: 3 recorded runs of 5 s, a 4 x 4 grid of 13-s lift-hold-returns
RECORDED_LIFT = lift_hold_return(
    rest_deg=10.0, hold_deg=60.0, rest_s=0.5, lift_s=1.5, hold_s=1.0, return_s=1.5, final_rest_s=0.5
)
GRID_LIFT = lift_hold_return(rest_s=2.0, lift_s=3.0, hold_s=3.0, return_s=3.0, final_rest_s=2.0)


def test_j_is_normalised_by_the_grid_so_the_grids_optimum_scores_least():
    grid = fig5_grid(hysteretic_plant(), np.array([0.3, 0.6]), np.array([0.8, 1.4]), GRID_LIFT)
    j = grid.j(grid.nu, grid.omega)
    assert float(grid.j(*grid.at(*grid.best()))) == pytest.approx(float(np.min(j)), rel=1e-12)
    assert np.min(j) >= 1.0 - 1e-12  # eq 18: each term at least its weight


def test_gains_tuned_on_the_identified_twin_score_on_the_hidden_plant_as_its_own_and_beat_paper_sim():
    # measured (seed 0, pamcore/identify/hidden.py's plant, its dead time left alone): J ratio twin 1.000,
    # paper-sim 1.16 (grid optimum (0.45, 1.4) on twin and hidden, (0.45, 0.8) on paper-sim); held-out
    # replay 0.110 deg against the base's 22.6 deg; 17 s
    _hidden, result = tuned_on_twin(
        0,
        np.linspace(0.15, 1.05, 4),
        np.linspace(0.2, 2.0, 4),
        trajectory=GRID_LIFT,
        recorded_lift=RECORDED_LIFT,
        recorded=(("ff+pid", 0.0), ("pid", 23.0), ("ff+fuzzy", 45.0)),
        parameters=CHANGED,
    )
    fit = result.identification.fit
    assert fit["holdout_angle_rms_deg"] < 0.5 * fit["base_holdout_angle_rms_deg"], fit
    assert result.j["hidden"] == pytest.approx(min(result.j.values()), rel=1e-12)
    assert result.ratios["twin"] <= 1.05, result
    assert result.j["paper-sim"] > result.j["twin"], result
