"""A tuning spec naming a stored plant model (issue 21 item 6): the job tunes on that model's plant."""

from __future__ import annotations

from pathlib import Path

import pytest

from app.auth import Principal
from app.db.plant_models import PlantModel
from app.schemas.tuning import TuningSpec
from app.services.errors import Invalid
from app.services.tuning import TuningService
from app.tuning.spec import plan
from pamcore.identify import plant_for
from pamcore.plant import default_plant
from pamcore.plant_file import overrides_of
from tests.app.services.twin_support import database

GRID = {"controller": "pid", "gains": [{"name": "k_p", "low": 0.05, "high": 0.1, "points": 2}], "payloads_kg": [10.0]}
MOVED = plant_for(default_plant(), {"viscous_damping_nms": 30.0, "muscle_force_scale": 0.8})


def _stored(tmp_path: Path):
    sessions = database(tmp_path)
    with sessions.begin() as session:
        for version, status in ((1, "done"), (2, "failed")):
            session.add(
                PlantModel(
                    name="arm",
                    version=version,
                    base="paper-sim",
                    status=status,
                    requested={},
                    runs={},
                    overrides=overrides_of(MOVED, default_plant()) if status == "done" else None,
                    created_by="olga",
                )
            )
    return sessions


def test_a_spec_naming_a_stored_model_tunes_on_its_plant_with_the_version_pinned(tmp_path: Path):
    sessions = _stored(tmp_path)
    service = TuningService(sessions, "sqlite://", lambda message: None)
    spec, plant = service._stored_plant(TuningSpec.model_validate({**GRID, "plant": {"model": "arm"}}))
    assert spec.plant.model_dump() == {"model": "arm", "version": 1}  # the newest with a fit
    assert plant == MOVED
    assert plan(spec, plant).plant == MOVED
    job = service.submit(Principal("olga", "operator"), TuningSpec.model_validate({**GRID, "plant": {"model": "arm"}}))
    assert job["spec"]["plant"] == {"model": "arm", "version": 1}


@pytest.mark.parametrize(
    ("plant", "field"),
    [
        ({"model": "nope"}, "plant.name"),
        ({"model": "arm", "version": 2}, "plant.version"),
        ({"model": "arm", "version": 3}, "plant.version"),
    ],
)
def test_a_stored_model_that_cannot_be_tuned_on_is_refused_naming_the_field(tmp_path: Path, plant, field):
    service = TuningService(_stored(tmp_path), "sqlite://", lambda message: None)
    with pytest.raises(Invalid) as caught:
        service.submit(Principal("olga", "operator"), TuningSpec.model_validate({**GRID, "plant": plant}))
    assert caught.value.field == field, caught.value


def test_plan_without_the_stored_plant_refuses_a_model_ref():
    with pytest.raises(Invalid) as caught:
        plan(TuningSpec.model_validate({**GRID, "plant": {"model": "arm"}}))
    assert caught.value.field == "plant"
