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


def test_a_saved_schedule_is_at_least_as_good_as_the_best_fixed_gains_from_0_to_45_kg(sessions):
    """The issue's case: fuzzy tuned at 11, 23 and 45 kg (the J optima of bench/bench_schedule.py's 7 x 7
    grid of g1 x h, g2 0.6; the 23-kg set is also the best fixed set over the three). Between the knots the
    interpolated gains lost to a fixed set (at 40 kg among others); the save adds knots until they lose
    nowhere on 0-45 kg, which an independent run of pamcore's scored kernel confirms."""
    import numpy as np

    from pamcore.batch import NU, OMEGA, score_runs
    from pamcore.controllers import make_controller
    from pamcore.controllers.gains import FuzzyGains, pack
    from pamcore.gain_schedule import GainSchedule
    from pamcore.metrics import combined_score
    from pamcore.plant import default_plant
    from pamcore.trajectory import lift_hold_return

    g1 = np.round(np.linspace(0.2, 0.9, 7), 10)
    h = np.round(np.linspace(0.3, 1.5, 7), 10)
    tuned = {11.0: (g1[1], h[2]), 23.0: (g1[2], h[2]), 45.0: (g1[3], h[3])}
    knots = [FuzzyGains(g1=float(a), g2=0.6, h=float(b)) for a, b in tuned.values()]
    c = make_controller("fuzzy")
    trajectory, plant = lift_hold_return(), default_plant()
    payloads = np.arange(46.0)

    def losses(schedule: GainSchedule) -> list[float]:
        """Payloads where the schedule's J (eq 18 over it and the fixed sets there) is above a fixed set's."""
        sets = [[schedule.at(m), *knots] for m in payloads]
        rows = np.stack([pack(g) for row in sets for g in row])
        at = np.repeat(payloads, len(sets[0]))
        s = score_runs(c.kind, c.model_vector, rows, [plant], np.zeros(at.size, int), at, trajectory)
        out = []
        for k, m in enumerate(payloads):
            j = combined_score(*(s[k * 4 : (k + 1) * 4, col] for col in (NU, OMEGA)))
            if j[0] > j[1:].min():
                out.append(float(m))
        return out

    as_tuned = losses(GainSchedule(payloads_kg=tuple(tuned), gains=tuple(knots)))
    assert 40.0 in as_tuned, as_tuned

    points = [{"payload_kg": m, "gains": {"g1": float(a), "g2": 0.6, "h": float(b)}} for m, (a, b) in tuned.items()]
    service = ScheduleService(sessions, LocalExecutor)
    # by default the save keeps its knots and says where it loses
    told = service.save(
        USER, ScheduleIn.model_validate({"name": "fuzzy lift", "controller": "fuzzy", "points": points})
    )
    assert told["payloads_kg"] == [11.0, 23.0, 45.0] and told["check"]["losses_kg"] == as_tuned
    assert not told["check"]["at_least_as_good"] and told["check"]["added_knots_kg"] == []
    assert told["check"]["status"] == "checked"
    assert f"worse than the best fixed set at {len(as_tuned)} payloads" in told["check"]["summary"]
    spec = ScheduleIn.model_validate({"name": "fuzzy lift", "controller": "fuzzy", "points": points, "add_knots": True})
    saved = service.save(USER, spec)
    assert saved["version"] == 2
    check = saved["check"]
    assert check["at_least_as_good"] and check["losses_kg"] == [] and "at every payload" in check["summary"]
    assert check["added_knots_kg"] and set(check["added_knots_kg"]) <= set(saved["payloads_kg"])
    assert {11.0, 23.0, 45.0} <= set(saved["payloads_kg"])
    assert losses(ScheduleService(sessions).schedule("fuzzy lift")) == []


def test_a_report_only_check_runs_after_the_save_has_answered(sessions):
    waiting = []
    service = ScheduleService(sessions, LocalExecutor, later=waiting.append)
    points = [{"payload_kg": 11, "gains": {"k_p": 1.0}}, {"payload_kg": 34, "gains": {"k_p": 2.0}}]
    saved = service.save(USER, ScheduleIn.model_validate({"name": "pid", "controller": "pid", "points": points}))
    assert saved["check"]["status"] == "pending" and len(waiting) == 1
    assert service.versions("pid")[0]["check"]["status"] == "pending"
    waiting.pop()()  # the service's thread
    check = service.versions("pid")[0]["check"]
    assert check["status"] == "checked" and check["payloads_kg"] == [float(m) for m in range(46)]
    assert len(check["j_scheduled"]) == 46 and check["fixed_sets"] == ["the 11-kg knot's set", "the 34-kg knot's set"]
