"""The twin's residual on the run list (app/services/twin_residuals.py, issue 21 item 4)."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.db import models as m
from app.db.plant_models import PlantModel
from app.schemas.api import RunList
from app.services.replay import ReplayService
from app.services.run_queries import RunQuery
from app.services.runs import RunService
from app.services.twin_residuals import TwinResiduals
from pamcore.identify import plant_for
from pamcore.plant import default_plant
from pamcore.trajectory import PayloadSchedule
from tests.app.services.twin_support import DT, database, simulated, store_run
from tests.support.wait import wait_for

DRIFTED = {"viscous_damping_nms": 22.0 * 1.4, "muscle_force_scale": 0.95 * 0.8}


@pytest.fixture
def runs(tmp_path: Path):
    """Two completed runs, on paper-sim and on a drifted arm, and a failed one without samples."""
    sessions = database(tmp_path)
    schedule = PayloadSchedule(23.0)
    same = store_run(sessions, simulated(default_plant(), "ff+pid", schedule, seed=1), schedule)
    drifted = store_run(sessions, simulated(plant_for(default_plant(), DRIFTED), "ff+pid", schedule, seed=2), schedule)
    with sessions.begin() as session:
        session.add(m.Run(status="failed", operator="x", controller="pid", gains={}, trajectory={}, payload_kg=0.0))
    return sessions, same, drifted


def _listed(sessions) -> dict[int, dict]:
    return {r["id"]: r for r in RunService(sessions, None, DT).search(RunQuery())["items"]}  # type: ignore[arg-type]


def test_each_completed_run_gets_the_open_loop_residual_once_and_the_list_shows_it(runs):
    sessions, same, drifted = runs
    assert all(r["twin_residual_deg"] is None and r["twin_model"] is None for r in _listed(sessions).values())
    residuals = TwinResiduals(sessions, DT)
    assert residuals.step()["run_id"] == drifted  # newest first
    assert residuals.step()["run_id"] == same
    assert residuals.step() is None  # the failed run has no samples: never tried
    listed = _listed(sessions)
    # with no stored model the chosen one is paper-sim: the run made on it is at the sensor noise (about
    # 0.1 deg), the drifted arm's stands out; both the same figure as GET /api/runs/{id}/twin
    twin = ReplayService(sessions, DT)
    for run_id in (same, drifted):
        assert listed[run_id]["twin_model"] == {"name": "paper-sim", "version": None}
        expected = twin.twin(run_id, "paper-sim", None)["angle_rms_deg"]
        assert listed[run_id]["twin_residual_deg"] == pytest.approx(expected, rel=1e-9)
    assert listed[same]["twin_residual_deg"] < 0.2
    assert listed[drifted]["twin_residual_deg"] > 5 * listed[same]["twin_residual_deg"]
    assert listed[3]["twin_residual_deg"] is None
    # as GET /api/runs answers: each item through the list's schema
    out = RunList(items=list(listed.values()), total=3, limit=50, offset=0).model_dump(mode="json")["items"]
    assert {i["id"]: i["twin_residual_deg"] for i in out} == {k: v["twin_residual_deg"] for k, v in listed.items()}


def test_the_chosen_model_is_the_newest_fit_and_is_named_with_the_residual(runs):
    sessions, _, drifted = runs
    overrides = {"arm": {"viscous_nms": 22.0 * 1.4 / 1.1}, "muscle_force_scale": 0.95 * 0.8}
    with sessions.begin() as session:
        common = {"base": "paper-sim", "requested": {}, "runs": {}, "created_by": "test"}
        session.add(PlantModel(name="arm", version=1, status="done", overrides=overrides, **common))
    out = TwinResiduals(sessions, DT).compute(drifted)
    assert out is not None and out["twin_model"] == {"name": "arm", "version": 1}
    assert out["twin_residual_deg"] < 0.2  # the model of the drifted arm replays it to the noise


def test_a_run_without_a_twin_is_skipped_and_not_tried_again(runs):
    sessions, _, _ = runs
    residuals = TwinResiduals(sessions, DT)
    assert residuals.compute(3) is None and 3 in residuals.skipped
    assert _listed(sessions)[3]["twin_residual_deg"] is None


def test_the_thread_fills_the_residuals_in_after_runs_end(runs):
    sessions, same, drifted = runs
    residuals = TwinResiduals(sessions, DT, idle_s=0.05)
    residuals.start()
    try:
        wait_for(lambda: all(_listed(sessions)[i]["twin_residual_deg"] is not None for i in (same, drifted)), 120.0)
    finally:
        residuals.stop()
    assert not residuals._thread.is_alive()


def test_nothing_is_replayed_while_a_run_is_in_progress(runs):
    sessions, _, drifted = runs
    running = [True]
    residuals = TwinResiduals(sessions, DT, busy=lambda: running[0])
    assert residuals.step() is None  # a run in progress: its replays would share the web process's GIL
    assert all(r["twin_residual_deg"] is None for r in _listed(sessions).values())
    running[0] = False
    assert residuals.step()["run_id"] == drifted
