"""The report's "model vs rig" on an identified twin (app/report/twin_vs_rig.py) and the study's named
plants (app/report/study.py::named_plants) it runs through."""

import dataclasses

import numpy as np
import pytest

from app.report import twin_vs_rig
from app.report.study import RIG, named_plants, open_loop, pid_grid, plant_of, run
from pamcore.identify import Identification
from pamcore.plant import default_plant, rig_like_plant
from pamcore.twin_tuning import hidden_plant


def test_named_plants_are_there_for_the_block_only_and_never_shadow_a_preset():
    plant = dataclasses.replace(default_plant(), inertia_scale=1.3)
    with named_plants({"arm": plant}):
        assert plant_of("arm") is plant
        with pytest.raises(ValueError, match="already a plant's name"), named_plants({"arm": plant}):
            pass
    with pytest.raises(KeyError):
        plant_of("arm")
    with pytest.raises(ValueError, match="rig-like"), named_plants({"rig-like": plant}):
        pass


def test_a_named_copy_of_a_preset_runs_as_the_preset_through_the_study_functions():
    with named_plants({"copy": rig_like_plant()}):
        angles = [run(name, "pid", 23.0).result.theta_measured for name in ("copy", RIG)]
        grids = [pid_grid(name, np.array([0.6, 1.4]), np.array([1.0, 2.5])).j for name in ("copy", RIG)]
        rests = [open_loop(name, 30.0, 23.0) for name in ("copy", RIG)]
    assert np.array_equal(angles[0], angles[1])
    assert np.array_equal(grids[0], grids[1])
    assert all(np.array_equal(a, b) for a, b in zip(vars(rests[0]).values(), vars(rests[1]).values(), strict=True))


def test_a_perfect_twin_predicts_every_verdict_and_paper_sims_misses_are_listed():
    # the twin given as the hidden plant itself: its verdicts are the rig's; paper-sim's are compared row by row
    hidden, factors = hidden_plant(0)
    fit = {"holdout_angle_rms_deg": 0.1, "holdout_pressure_rms_kpa": 2.0, "base_holdout_angle_rms_deg": 20.0}
    perfect = Identification(
        base=hidden,
        plant=hidden,
        parameters={},
        intervals={},
        identifiable={},
        fit=fit,
        starts=1,
        evaluations=0,
        cost=0.0,
    )
    result = twin_vs_rig.compare(0, twin=(hidden, factors, perfect))
    n = len(result.rows)
    assert n >= 55
    assert result.twin_wrong == []
    assert all(r.paper_sim != r.rig for r in result.paper_sim_wrong)
    assert result.paper_sim_wrong  # the hidden plant moves 8 parameters 10-40 %: some verdict moves with them
    text = "\n".join(twin_vs_rig.section(result, 0))
    assert f"on the twin 0 of {n} verdicts differ" in text
    assert f"paper-sim {len(result.paper_sim_wrong)} of {n}" in text
    assert all(f"| {r.key} |" in text for r in result.paper_sim_wrong)
    assert RIG not in (twin_vs_rig.RIG_NAME, twin_vs_rig.TWIN_NAME)
