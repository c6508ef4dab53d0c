"""A new model recomputes the stored runs' twin residuals (app/services/twin_residuals.py, issue 21): when
another fit becomes the chosen model, the background thread replays the runs again on it, and the run
list names the model each residual is of."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.db.plant_models import PlantModel
from app.services.run_queries import RunQuery
from app.services.runs import RunService
from app.services.twin_residuals import TwinResiduals
from pamcore.identify import plant_for
from pamcore.plant import default_plant
from pamcore.trajectory import PayloadSchedule
from tests.app.services.twin_support import DT, database, simulated, store_run
from tests.support.wait import wait_for

DRIFTED = {"viscous_damping_nms": 22.0 * 1.4, "muscle_force_scale": 0.95 * 0.8}
# the drifted arm as a plant file on paper-sim (friction_scale 1.1: viscous_nms is the model's own)
DRIFTED_OVERRIDES = {"arm": {"viscous_nms": 22.0 * 1.4 / 1.1}, "muscle_force_scale": 0.95 * 0.8}


@pytest.fixture
def runs(tmp_path: Path):
    """Two completed runs on a drifted arm."""
    sessions = database(tmp_path)
    schedule = PayloadSchedule(23.0)
    arm = plant_for(default_plant(), DRIFTED)
    ids = [store_run(sessions, simulated(arm, "ff+pid", schedule, seed=k), schedule) for k in (1, 2)]
    return sessions, ids


def _store_model(sessions, version: int, overrides: dict) -> None:
    with sessions.begin() as session:
        common = {"base": "paper-sim", "requested": {}, "runs": {}, "created_by": "test"}
        session.add(PlantModel(name="arm", version=version, status="done", overrides=overrides, **common))


def _listed(sessions, ids: list[int]) -> list[tuple[float | None, dict | None]]:
    items = {r["id"]: r for r in RunService(sessions, None, DT).search(RunQuery())["items"]}  # type: ignore[arg-type]
    return [(items[i]["twin_residual_deg"], items[i]["twin_model"]) for i in ids]


def _all_of(sessions, ids: list[int], model: dict) -> list[tuple[float | None, dict | None]] | None:
    """The runs' residuals once every one is of model, else None."""
    listed = _listed(sessions, ids)
    return listed if all(m == model for _, m in listed) else None


def test_a_new_model_recomputes_the_stored_residuals_and_the_list_names_it(runs):
    sessions, ids = runs
    residuals = TwinResiduals(sessions, DT, idle_s=0.05)
    residuals.start()
    try:
        paper = {"name": "paper-sim", "version": None}
        before = wait_for(lambda: _all_of(sessions, ids, paper), 120.0)
        assert all(r is not None and r > 1.0 for r, _ in before)  # paper-sim misses the drifted arm by degrees
        _store_model(sessions, 1, DRIFTED_OVERRIDES)  # a fit of the arm ends
        v1 = {"name": "arm", "version": 1}
        after = wait_for(lambda: _all_of(sessions, ids, v1), 120.0)
        assert all(r is not None and r < 0.2 for r, _ in after)  # the arm's own model: the sensor noise
        _store_model(sessions, 2, {"muscle_force_scale": 0.95 * 0.8})  # a worse fit, newer: chosen all the same
        v2 = {"name": "arm", "version": 2}
        latest = wait_for(lambda: _all_of(sessions, ids, v2), 120.0)
        assert all(r is not None and r > 2 * a for (r, _), (a, _) in zip(latest, after, strict=True))
    finally:
        residuals.stop()


def test_runs_are_recomputed_newest_first_only_once_per_model_and_not_while_a_run_is_in_progress(runs):
    sessions, (older, newer) = runs
    running = [False]
    residuals = TwinResiduals(sessions, DT, busy=lambda: running[0])
    assert [residuals.step()["run_id"], residuals.step()["run_id"], residuals.step()] == [newer, older, None]
    _store_model(sessions, 1, DRIFTED_OVERRIDES)
    running[0] = True
    assert residuals.step() is None  # a run in progress: nothing is replayed
    assert all(m == {"name": "paper-sim", "version": None} for _, m in _listed(sessions, [older, newer]))
    running[0] = False
    assert [residuals.step()["run_id"], residuals.step()["run_id"], residuals.step()] == [newer, older, None]
    assert all(m == {"name": "arm", "version": 1} for _, m in _listed(sessions, [older, newer]))
