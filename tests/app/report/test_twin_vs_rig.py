"""The report's "model vs rig" on an identified twin (app/report/twin_vs_rig.py) and the study's named
plants (app/report/plants.py::named_plants) it runs through."""

import dataclasses

import numpy as np
import pytest

from app.report import twin_vs_rig
from app.report.claims import NO, PARTLY, YES, Claim
from app.report.plants import named_plants, plant_of
from app.report.study import RIG, open_loop, pid_grid, run
from pamcore.identify import Identification
from pamcore.identify.hidden import hidden_plant
from pamcore.plant import default_plant, rig_like_plant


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


def _claim(key: str, verdict: str, measured: str = "1.0") -> Claim:
    return Claim(key, "fig10", "x", "the paper", "yes if", measured, verdict, "")


def test_the_rows_the_twin_and_paper_sim_get_wrong_against_the_rig_are_listed_and_shown():
    drawn = hidden_plant(0, dead_times_s=())
    hidden, factors = drawn.plant, drawn.factors
    fit = {"holdout_angle_rms_deg": 0.1, "holdout_pressure_rms_kpa": 2.0, "base_holdout_angle_rms_deg": 20.0}
    found = Identification(
        base=hidden, plant=hidden, parameters={}, intervals={}, identifiable={}, fit=fit, starts=1, evaluations=0,
        cost=0.0,
    )  # fmt: skip
    rig = [_claim("a", YES), _claim("b", NO), _claim("c", PARTLY)]
    twin = [_claim("a", YES), _claim("b", YES, "2.0"), _claim("c", PARTLY)]
    paper_sim = [_claim("a", NO, "3.0"), _claim("b", NO), _claim("c", YES)]
    result = twin_vs_rig.judge(factors, found, rig, twin, paper_sim)
    assert [r.key for r in result.twin_wrong] == ["b"]
    assert [r.key for r in result.paper_sim_wrong] == ["a", "c"]
    assert (result.twin_wrong[0].twin, result.twin_wrong[0].twin_measured) == (YES, "2.0")
    text = "\n".join(twin_vs_rig.section(result, 0))
    assert "on the twin 1 of 3 verdicts differ" in text and "paper-sim 2 of 3" in text
    assert "| a | yes | yes | no | 1.0 | 1.0 | 3.0 |" in text and "| b |" in text and "| c |" in text
    # the perfect twin predicts every verdict: nothing to list
    assert twin_vs_rig.judge(factors, found, rig, rig, rig).twin_wrong == []
    with pytest.raises(ValueError, match="differ"):
        twin_vs_rig.judge(factors, found, rig, twin[:2], paper_sim)
    assert RIG not in (twin_vs_rig.RIG_NAME, twin_vs_rig.TWIN_NAME)
