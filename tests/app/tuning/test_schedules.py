"""Schedules from a job's optimum per payload and by hand: stored, versioned, checked."""

from __future__ import annotations

import pytest

from app.auth import Principal
from app.schemas.tuning import ScheduleIn, TuningSpec
from app.services.errors import Invalid
from app.services.schedules import ScheduleService
from app.tuning.runner import execute, submit
from app.tuning.work import LocalExecutor
from tests.app.tuning.conftest import SHORT

USER = Principal("sam", "operator")


def test_a_schedule_from_a_grid_job_and_by_hand_with_versions(store, db_url, sessions):
    spec = TuningSpec.model_validate(
        {
            "controller": "fuzzy",
            "gains": [{"name": "h", "low": 0.4, "high": 1.2, "points": 3}],
            "fixed_gains": {"g2": 0.6},
            "payloads_kg": [45.0, 11.0],
            "trajectory": SHORT,
        }
    )
    job_id, checked = submit(store, "tester", spec)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    result = store.get(job_id)["result"]
    service = ScheduleService(sessions)
    saved = service.save(USER, ScheduleIn(name="fuzzy lift", from_job=job_id))
    assert saved["version"] == 1 and saved["payloads_kg"] == [11.0, 45.0] and saved["source_job_id"] == job_id
    best = {p["payload_kg"]: p["best"]["j"]["gains"]["h"] for p in result["per_payload"]}
    assert [g["h"] for g in saved["gains"]] == [best[11.0], best[45.0]]
    assert all(g["g2"] == 0.6 for g in saved["gains"])
    by_hand = service.save(
        USER,
        ScheduleIn.model_validate(
            {
                "name": "fuzzy lift",
                "controller": "fuzzy",
                "points": [{"payload_kg": 23, "gains": {"h": 0.7}}, {"payload_kg": 11, "gains": {"h": 0.5}}],
            }
        ),
    )
    assert by_hand["version"] == 2 and by_hand["payloads_kg"] == [11.0, 23.0]
    assert [v["version"] for v in service.versions("fuzzy lift")] == [1, 2]
    assert [s["version"] for s in service.latest()] == [2]
    schedule = service.schedule("fuzzy lift", 1)
    assert schedule.at(11.0).h == best[11.0]
    assert service.schedule("fuzzy lift").at(17.0).h == pytest.approx(0.6)


def test_bad_schedules_are_refused(sessions):
    service = ScheduleService(sessions)
    with pytest.raises(Invalid, match="h"):
        service.save(
            USER,
            ScheduleIn.model_validate(
                {"name": "x", "controller": "fuzzy", "points": [{"payload_kg": 11, "gains": {"h": 9.0}}]}
            ),
        )
    with pytest.raises(Invalid, match="increase"):
        service.save(
            USER,
            ScheduleIn.model_validate(
                {
                    "name": "x",
                    "controller": "pid",
                    "points": [{"payload_kg": 11, "gains": {}}, {"payload_kg": 11, "gains": {"k_p": 2}}],
                }
            ),
        )
    with pytest.raises(ValueError):
        ScheduleIn.model_validate({"name": "x", "controller": "pid"})
    assert service.latest() == []
