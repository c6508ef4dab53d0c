"""Counterfactual replay and the twin of a run (app/services/replay.py) on a throwaway database."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select

from app.auth import Principal
from app.db import models as m
from app.schemas.models import ReplayIn
from app.services.errors import Invalid, NotFound
from app.services.recorder import RECORDED, load_samples
from app.services.replay import ReplayService
from pamcore.plant import default_plant
from pamcore.trajectory import PayloadChange, PayloadSchedule
from tests.app.services.twin_support import DT, database, simulated, store_run

OLGA = Principal("olga", "operator")
THETA = RECORDED.index("theta")
PRESSURE = RECORDED.index("pressure")
PAYLOAD = RECORDED.index("payload_kg")
GAINS = {"k_p": 0.08, "k_i": 0.02}
SCHEDULE = PayloadSchedule(20.0, (PayloadChange(2.0, 30.0, 0.5),))


@pytest.fixture
def recorded(tmp_path: Path):
    sessions = database(tmp_path)
    result = simulated(default_plant(), "ff+pid", SCHEDULE, GAINS, seed=3)
    return sessions, result, store_run(sessions, result, SCHEDULE)


def _samples(sessions, run_id: int) -> np.ndarray:
    with sessions() as session:
        return load_samples(session, run_id)


def test_replay_with_the_runs_own_plant_controller_and_gains_is_the_run(recorded):
    sessions, result, run_id = recorded
    svc = ReplayService(sessions, DT)
    body = ReplayIn(controller="ff+pid", gains=GAINS, model={"name": "paper-sim"}, seed=3)
    replay_id = svc.replay(OLGA, run_id, body)["id"]
    replayed = _samples(sessions, replay_id)
    assert len(replayed) == result.t.size
    # the payload change came from the source's events: the replay carried the same payload, tick by tick
    np.testing.assert_array_equal(replayed[:, PAYLOAD], result.payload_kg)
    assert np.max(np.abs(np.degrees(replayed[:, THETA] - result.theta_measured))) < 1e-9
    assert np.max(np.abs(replayed[:, PRESSURE] - result.pressure_measured)) < 1e-6
    with sessions() as session:
        source, replay = session.get(m.Run, run_id), session.get(m.Run, replay_id)
        assert replay.source_run_id == run_id and replay.status == "completed"
        assert replay.metrics["nu"] == pytest.approx(source.metrics["nu"], rel=1e-12)
    # a replay of the replay, with its own plant, controller and gains (its seed by default), is it again
    again = svc.replay(OLGA, replay_id, ReplayIn(controller="ff+pid", gains=GAINS, model={"name": "paper-sim"}))
    assert np.max(np.abs(np.degrees(_samples(sessions, again["id"])[:, THETA] - replayed[:, THETA]))) < 1e-9


def test_other_gains_or_another_plant_change_the_replay(recorded):
    sessions, result, run_id = recorded
    svc = ReplayService(sessions, DT)
    softer = svc.replay(OLGA, run_id, ReplayIn(controller="ff+pid", gains={"k_p": 0.02}, model={"name": "paper-sim"}))
    heavier = svc.replay(OLGA, run_id, ReplayIn(controller="ff+pid", gains=GAINS, model={"name": "rig-like"}, seed=3))
    for other in (softer, heavier):
        theta = _samples(sessions, other["id"])[:, THETA]
        assert np.max(np.abs(np.degrees(theta - result.theta_measured))) > 0.5


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"controller": "ff+pid", "model": {"name": "no-such-model"}}, "model.name"),
        ({"controller": "ff+pid", "model": {"name": "paper-sim", "version": 2}}, "model.version"),
        ({"controller": "ff+pid", "gains": {"k_p": -1.0}, "model": {"name": "paper-sim"}}, "gains.k_p"),
        ({"controller": "ff+pid", "gains": {"no_gain": 1.0}, "model": {"name": "paper-sim"}}, "gains.no_gain"),
    ],
)
def test_bad_replays_are_refused_naming_the_field_and_store_nothing(recorded, body, field):
    sessions, _, run_id = recorded
    with pytest.raises(Invalid) as caught:
        ReplayService(sessions, DT).replay(OLGA, run_id, ReplayIn.model_validate(body))
    assert caught.value.field == field, caught.value
    with sessions() as session:
        assert session.scalar(select(func.count()).select_from(m.Run)) == 1


def test_a_replay_of_no_run_is_not_found(recorded):
    sessions, _, _ = recorded
    with pytest.raises(NotFound):
        ReplayService(sessions, DT).replay(OLGA, 99, ReplayIn(controller="pid", model={"name": "paper-sim"}))


def test_the_twin_on_the_runs_own_plant_leaves_the_sensor_noise_per_phase(recorded):
    sessions, _, run_id = recorded
    svc = ReplayService(sessions, DT)
    own = svc.twin(run_id, "paper-sim", None, every=10)
    assert [p["name"] for p in own["phases"]] == ["rest", "lift", "hold", "return", "final_rest"]
    # the simulated rig's angle sensor: 0.1 deg noise with 0.044 deg quantisation, 2 kPa pressure noise
    for phase in own["phases"]:
        assert 0.08 < phase["angle_rms_deg"] < 0.14, phase
        assert 1.5 < phase["pressure_rms_kpa"] < 2.5, phase
    assert len(own["twin_angle_deg"]) == len(own["angle_deg"]) == math.ceil(len(_samples(sessions, run_id)) / 10)
    # another plant (the rig's low-pressure deficit): its twin is farther from the run
    rig_like = svc.twin(run_id, "rig-like", None)
    assert rig_like["angle_rms_deg"] > 3 * own["angle_rms_deg"]
