"""How jobs end when the service does: a normal stop leaves queued jobs `interrupted` (never `cancelled`),
and a crashed job's end is the last time it was seen alive, not the next start's."""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from app.auth import Principal
from app.schemas.tuning import TuningSpec
from app.services.tuning import TuningService
from app.tuning.cluster import ClusterConfig
from app.tuning.store import TuningStore
from tests.app.tuning.conftest import SHORT

SPEC = TuningSpec.model_validate(
    {
        "controller": "fuzzy",
        "gains": [{"name": "h", "low": 0.4, "high": 1.2, "points": 3}],
        "fixed_gains": {"g2": 0.6},
        "payloads_kg": [23.0],
        "trajectory": SHORT,
    }
)


def test_a_normal_stop_leaves_queued_jobs_interrupted_not_cancelled(sessions):
    # not started: no cluster, no job thread; the jobs wait in its queue as they do behind a running job
    service = TuningService(sessions, "sqlite://", broadcast=lambda message: None, config=ClusterConfig(workers=0))
    user = Principal("tina", "operator")
    ids = [service.submit(user, SPEC)["id"] for _ in range(2)]
    service.stop()
    service._run_jobs()  # the job thread's turn at the queue after the stop: both items, then the end mark
    for job_id in ids:
        job = service.get(job_id)
        assert job["status"] == "interrupted", job
        assert job["status_reason"] == "the service stopped before the job started"


class Clock:
    def __init__(self) -> None:
        self.now = datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC)

    def __call__(self) -> datetime:
        return self.now


def _utc(value: datetime) -> datetime:
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


def test_a_crashed_job_ends_at_its_last_progress_not_at_the_next_start(sessions):
    clock = Clock()
    store = TuningStore(sessions, clock)
    running = store.create("cli", SPEC.model_dump(mode="json"), 3)
    queued = store.create("cli", SPEC.model_dump(mode="json"), 3)
    store.start(running)
    clock.now += timedelta(seconds=5)
    point = {"idx": 0, "candidate": 0, "trial": None, "gains": {"h": 0.4}, "payload_kg": 23.0, "draw": None}
    store.add_points(running, [{**point, "nu": 1.0, "omega": 1.0, "rms_error_deg": 1.0, "max_error_deg": 2.0}], 5.0)
    last_seen = clock.now
    clock.now += timedelta(hours=3)  # the process died; the service starts again much later
    assert sorted(TuningStore(sessions, clock).mark_interrupted()) == [running, queued]
    crashed, waiting = store.get(running), store.get(queued)
    assert crashed["status"] == waiting["status"] == "interrupted"
    assert _utc(crashed["ended_at"]) == last_seen
    assert crashed["status_reason"] == "the service stopped during the job"
    assert _utc(waiting["ended_at"]) == last_seen  # it waited behind the crashed job until then
    assert waiting["status_reason"] == "the service stopped before the job started"
    assert crashed["progress"]["points_done"] == 1
