"""Stored plant models (app/services/models.py): checked requests, a fit in a process of its own,
versions, and the plant a stored model makes."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import func, select

from app.auth import Principal
from app.db import models as m
from app.db.plant_models import PlantModel
from app.schemas.models import ModelCreate
from app.services.errors import Invalid
from app.services.models import ModelService, stored_plant
from app.services.replay import ReplayService
from pamcore.identify import parameter_values, plant_for
from pamcore.plant import default_plant
from pamcore.trajectory import PayloadSchedule
from tests.app.services.twin_support import DT, database, simulated, store_run

OLGA = Principal("olga", "operator")
# paper-sim with three parameters moved 20-30 %
TRUTH = {"viscous_damping_nms": 22.0 * 1.3, "muscle_force_scale": 0.95 * 0.8, "valve_discharge_scale": 0.8}


@pytest.fixture
def hidden(tmp_path: Path):
    sessions = database(tmp_path)
    plant = plant_for(default_plant(), TRUTH)
    ids = []
    for seed, (controller, payload_kg) in enumerate((("ff+pid", 0.0), ("pid", 40.0), ("ff+fuzzy", 20.0))):
        schedule = PayloadSchedule(payload_kg)
        ids.append(store_run(sessions, simulated(plant, controller, schedule, seed=seed), schedule))
    return sessions, plant, ids


def _count(sessions) -> int:
    with sessions() as session:
        return session.scalar(select(func.count()).select_from(PlantModel)) or 0


@pytest.mark.parametrize(
    ("change", "field", "reason"),
    [
        ({"runs": [1, 99]}, "runs.1", "no run 99"),
        ({"runs": [1, 4]}, "runs.1", "no recorded samples"),
        ({"holdout_runs": [99]}, "holdout_runs.0", "no run 99"),
        ({"parameters": ["viscous_damping_nms", "warp_factor"]}, "parameters.1", "'warp_factor' is not a parameter"),
        ({"base": "moon-sim"}, "base", "not a plant preset"),
        ({"name": "paper-sim"}, "name", "a preset's name"),
        ({"runs": [1, 2, 1]}, "runs.2", "named twice"),
        ({"holdout_runs": [2]}, "holdout_runs.0", "also in runs"),
        ({"bounds": {"muscle_force_scale": [1.2, 0.9]}}, "bounds.muscle_force_scale", "not below high"),
        ({"bounds": {"muscle_force_scale": [0.1, 0.9]}}, "bounds.muscle_force_scale", "outside the parameter's range"),
        (
            {"bounds": {"dead_time_s": [0.0, 0.01]}, "parameters": ["muscle_force_scale"]},
            "bounds.dead_time_s",
            "not one",
        ),
    ],
)
def test_bad_requests_name_the_field_and_the_reason_and_store_nothing(hidden, change, field, reason):
    sessions, _, _ = hidden
    with sessions.begin() as session:  # run 4: a run that never recorded a sample
        session.add(m.Run(status="failed", operator="x", controller="pid", gains={}, trajectory={}, payload_kg=0.0))
    svc = ModelService(sessions)
    body = ModelCreate.model_validate({"name": "arm", "runs": [1, 2], **change})
    with pytest.raises(Invalid) as caught:
        svc.create(OLGA, body)
    assert caught.value.field == field and reason in caught.value.reason, caught.value
    assert _count(sessions) == 0


def test_nan_and_non_integer_ids_are_refused_by_the_schema():
    for bad in ({"runs": [float("nan")]}, {"runs": [1.5]}, {"runs": ["1"]}, {"runs": []}):
        with pytest.raises(ValueError):
            ModelCreate.model_validate({"name": "arm", **bad})
    with pytest.raises(ValueError):
        ModelCreate.model_validate({"name": "arm", "runs": [1], "bounds": {"dead_time_s": [0.0, float("nan")]}})


def test_a_fit_in_its_own_process_is_stored_versioned_and_makes_the_plant(hidden):
    sessions, plant, ids = hidden
    svc = ModelService(sessions)
    body = ModelCreate(name="arm", runs=ids[:2], holdout_runs=ids[2:], parameters=list(TRUTH), starts=1)
    queued = svc.create(OLGA, body)
    assert (queued["version"], queued["status"]) == (1, "queued")
    done = svc.wait("arm", 1, 300.0)
    assert done["status"] == "done", done
    assert done["ran_on"] == "process"
    fit = done["fit"]
    assert fit["holdout_angle_rms_deg"] <= 0.5 and fit["holdout_pressure_rms_kpa"] <= 10.0, fit
    assert fit["holdout_angle_rms_deg"] <= 0.5 * fit["base_holdout_angle_rms_deg"], fit
    truth = parameter_values(plant, default_plant(), list(TRUTH))
    for name, ok in done["identifiable"].items():
        assert ok, done
        low, high = done["intervals"][name]
        assert low <= truth[name] <= high, (name, truth[name], done)
    # the stored model is a plant: the twin of a run on it leaves the sensor noise, paper-sim's does not
    model_plant, what = stored_plant(sessions, "arm", None)
    assert what == {"name": "arm", "version": 1, "base": "paper-sim", "overrides": done["overrides"]}
    assert parameter_values(model_plant, default_plant(), list(TRUTH)) == done["parameters"]
    replays = ReplayService(sessions, DT)
    assert replays.twin(ids[2], None, None)["model"]["name"] == "arm"
    assert (
        replays.twin(ids[2], "arm", 1)["angle_rms_deg"] < 0.5 * replays.twin(ids[2], "paper-sim", None)["angle_rms_deg"]
    )
    # the same name again: version 2, the newest in the list, version 1 kept
    svc.create(OLGA, body.model_copy(update={"starts": 1, "seed": 1}))
    assert [r["version"] for r in svc.versions("arm")] == [2, 1]
    assert [(r["name"], r["version"]) for r in svc.newest()["models"]] == [("arm", 2)]
    assert svc.get("arm", 1)["status"] == "done"
    assert svc.wait("arm", 2, 300.0)["status"] == "done"


def test_a_fit_left_unfinished_by_the_previous_start_is_failed(hidden):
    sessions, _, _ = hidden
    with sessions.begin() as session:
        session.add(
            PlantModel(name="arm", version=1, base="paper-sim", status="running", requested={}, runs={}, created_by="x")
        )
    svc = ModelService(sessions)
    assert svc.interrupted == ["arm v1"]
    out = svc.get("arm")
    assert out["status"] == "failed" and "stopped" in out["error"]
    with pytest.raises(Invalid):
        stored_plant(sessions, "arm", 1)


def test_with_a_cluster_the_fit_runs_there(hidden):
    from distributed import Client, LocalCluster

    sessions, _, ids = hidden
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    with cluster, Client(cluster) as client:
        svc = ModelService(sessions, cluster=lambda wait_s: client)
        body = ModelCreate(name="arm", runs=ids[:1], parameters=["muscle_force_scale"], starts=1)
        svc.create(OLGA, body)
        done = svc.wait("arm", 1, 300.0)
    assert (done["status"], done["ran_on"]) == ("done", "cluster"), done
    # one of the three moved parameters fitted alone soaks up the others: moved from the base, not the truth
    assert done["parameters"]["muscle_force_scale"] < 0.9, done
