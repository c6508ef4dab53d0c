"""Tuning jobs and their points in pamlab's database, and Optuna's RDB storage in the same database."""

from __future__ import annotations

import math
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Table, and_, bindparam, delete, func, insert, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import ServiceState
from app.db.tuning import TuningJob, TuningPoint
from app.services.errors import Conflict, NotFound

UNFINISHED = ("queued", "running")
BEAT_PREFIX = "tuning_beat:"  # service_state rows: a running job's last sign of life (ISO time)
POINT_FLOATS = ("payload_kg", "nu", "omega", "j", "rms_error_deg", "max_error_deg")


def _finite(value: Any) -> Any:
    return value if not isinstance(value, float) or math.isfinite(value) else None


def _now() -> datetime:
    return datetime.now(UTC)


def _aware(value: datetime) -> datetime:
    # SQLite hands timezone-aware columns back naive; they were written in UTC
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


class TuningStore:
    """clock: the wall clock of job times (a test passes its own)."""

    def __init__(self, sessions: sessionmaker[Session], clock: Callable[[], datetime] = _now) -> None:
        self.sessions = sessions
        self.clock = clock

    def _beat(self, s: Session, job_id: int) -> None:
        """Record that the job is alive now: a job whose process dies keeps this as its end time."""
        name = f"{BEAT_PREFIX}{job_id}"
        value = self.clock().isoformat()
        row = s.get(ServiceState, name)
        if row is None:
            s.add(ServiceState(name=name, value=value))
        else:
            row.value = value

    def create(self, operator: str, spec: dict[str, Any], points_total: int) -> int:
        with self.sessions.begin() as s:
            job = TuningJob(
                created_at=self.clock(),
                status="queued",
                operator=operator,
                kind=spec["kind"],
                controller=spec["controller"],
                spec=spec,
                points_total=points_total,
                points_done=0,
            )
            s.add(job)
            s.flush()
            return job.id

    def start(self, job_id: int, study_name: str | None = None) -> None:
        with self.sessions.begin() as s:
            s.execute(
                update(TuningJob)
                .where(TuningJob.id == job_id)
                .values(status="running", started_at=self.clock(), study_name=study_name)
            )
            self._beat(s, job_id)

    def requeue(self, job_id: int) -> dict[str, Any]:
        """An interrupted Optuna job queued again to go on with its study (Conflict for any other job).
        Its points and study stay; started_at becomes the time it starts again."""
        with self.sessions.begin() as s:
            job = s.get(TuningJob, job_id, with_for_update=True)
            if job is None:
                raise NotFound(f"tuning job {job_id}")
            if job.status != "interrupted":
                raise Conflict(f"tuning job {job_id} is {job.status}; only an interrupted job resumes")
            if job.kind != "optuna" or job.study_name is None:
                raise Conflict(
                    f"tuning job {job_id} is a {job.kind} job without a study to go on with; only an Optuna job "
                    "resumes (submit a grid or robust job again)"
                )
            job.status, job.status_reason, job.ended_at = "queued", "resumed after an interruption", None
            return job_dict(job, with_result=False)

    def points(self, job_id: int) -> list[dict[str, Any]]:
        with self.sessions() as s:
            rows = s.scalars(select(TuningPoint).where(TuningPoint.job_id == job_id).order_by(TuningPoint.idx))
            return [point_dict(p) for p in rows]

    def drop_points(self, job_id: int, idx: list[int]) -> None:
        if not idx:
            return
        with self.sessions.begin() as s:
            where = (TuningPoint.job_id == job_id) & TuningPoint.idx.in_(idx)
            gone = s.scalar(select(func.count()).select_from(TuningPoint).where(where)) or 0
            s.execute(delete(TuningPoint).where(where))
            s.execute(update(TuningJob).where(TuningJob.id == job_id).values(points_done=TuningJob.points_done - gone))

    def add_points(self, job_id: int, rows: list[dict[str, Any]], elapsed_s: float) -> None:
        if not rows:
            return
        clean = [{**{k: _finite(v) for k, v in r.items()}, "job_id": job_id} for r in rows]
        with self.sessions.begin() as s:
            s.execute(insert(TuningPoint), clean)
            s.execute(
                update(TuningJob)
                .where(TuningJob.id == job_id)
                .values(points_done=TuningJob.points_done + len(rows), elapsed_s=elapsed_s)
            )
            self._beat(s, job_id)

    def set_j(self, job_id: int, j: dict[int, float]) -> None:
        if not j:
            return
        table = TuningPoint.__table__
        assert isinstance(table, Table)
        stmt = (
            update(table)
            .where(and_(table.c.job_id == bindparam("b_job"), table.c.idx == bindparam("b_idx")))
            .values(j=bindparam("b_j"))
        )
        with self.sessions.begin() as s:
            s.connection().execute(stmt, [{"b_job": job_id, "b_idx": i, "b_j": _finite(v)} for i, v in j.items()])

    def finish(
        self, job_id: int, status: str, reason: str | None, result: dict[str, Any] | None, elapsed_s: float
    ) -> None:
        with self.sessions.begin() as s:
            s.execute(
                update(TuningJob)
                .where(TuningJob.id == job_id)
                .values(status=status, status_reason=reason, result=result, ended_at=self.clock(), elapsed_s=elapsed_s)
            )
            s.execute(delete(ServiceState).where(ServiceState.name == f"{BEAT_PREFIX}{job_id}"))

    def mark_interrupted(self) -> list[int]:
        """Jobs a stopped or crashed service left queued or running: interrupted, with the points they had,
        ended when they were last seen alive (their last stored progress), not now: a crash's time is
        what the record should say. A queued job never beat; it ended no earlier than the last job that did."""
        with self.sessions.begin() as s:
            jobs = list(s.scalars(select(TuningJob).where(TuningJob.status.in_(UNFINISHED))))
            beats = {
                row.name: _aware(datetime.fromisoformat(row.value))
                for row in s.scalars(select(ServiceState).where(ServiceState.name.startswith(BEAT_PREFIX)))
            }
            latest = max(beats.values(), default=None)
            for job in jobs:
                seen = [_aware(job.created_at)]
                if job.started_at is not None:
                    seen.append(_aware(job.started_at))
                beat = beats.get(f"{BEAT_PREFIX}{job.id}")
                if beat is not None:
                    seen.append(beat)
                elif job.status == "queued" and latest is not None:
                    seen.append(latest)
                job.ended_at = max(seen)
                job.status = "interrupted"
                job.status_reason = (
                    "the service stopped during the job"
                    if job.started_at is not None
                    else "the service stopped before the job started"
                )
            s.execute(delete(ServiceState).where(ServiceState.name.startswith(BEAT_PREFIX)))
        return [job.id for job in jobs]

    def status(self, job_id: int) -> str:
        with self.sessions() as s:
            value = s.scalar(select(TuningJob.status).where(TuningJob.id == job_id))
        if value is None:
            raise NotFound(f"tuning job {job_id}")
        return value

    def check_cancellable(self, job_id: int) -> None:
        status = self.status(job_id)
        if status not in UNFINISHED:
            raise Conflict(f"tuning job {job_id} is {status}")

    def get(self, job_id: int, with_points: bool = False) -> dict[str, Any]:
        with self.sessions() as s:
            job = s.get(TuningJob, job_id)
            if job is None:
                raise NotFound(f"tuning job {job_id}")
            out = job_dict(job, with_result=True)
            if with_points:
                rows = s.scalars(select(TuningPoint).where(TuningPoint.job_id == job_id).order_by(TuningPoint.idx))
                out["points"] = [point_dict(p) for p in rows]
        return out

    def list(self, limit: int, offset: int) -> dict[str, Any]:
        with self.sessions() as s:
            total = s.scalar(select(func.count()).select_from(TuningJob)) or 0
            jobs = s.scalars(select(TuningJob).order_by(TuningJob.id.desc()).limit(limit).offset(offset))
            return {"total": total, "jobs": [job_dict(j, with_result=False) for j in jobs]}


def job_dict(job: TuningJob, with_result: bool) -> dict[str, Any]:
    elapsed = job.elapsed_s
    rate = job.points_done / elapsed if elapsed and job.points_done else None
    return {
        "id": job.id,
        "status": job.status,
        "status_reason": job.status_reason,
        "kind": job.kind,
        "controller": job.controller,
        "operator": job.operator,
        "created_at": job.created_at,
        "started_at": job.started_at,
        "ended_at": job.ended_at,
        "spec": job.spec,
        "progress": {
            "points_done": job.points_done,
            "points_total": job.points_total,
            "rate_points_s": rate,
            "eta_s": (job.points_total - job.points_done) / rate if rate and job.status in UNFINISHED else None,
            "elapsed_s": elapsed,
        },
        "result": job.result if with_result else None,
    }


def point_dict(p: TuningPoint) -> dict[str, Any]:
    return {
        "idx": p.idx,
        "candidate": p.candidate,
        "trial": p.trial,
        "gains": p.gains,
        "payload_kg": p.payload_kg,
        "draw": p.draw,
        "plant": p.plant,
        "nu": p.nu,
        "omega": p.omega,
        "j": p.j,
        "rms_error_deg": p.rms_error_deg,
        "max_error_deg": p.max_error_deg,
    }


def optuna_storage(url: str) -> Any:
    """Optuna's RDB storage on pamlab's database (SQLite or PostgreSQL): Optuna creates and checks its own
    tables and its own `alembic_version` (pamlab's revision is in `pamlab_alembic_version`, migrations/env.py),
    so a study opens with plain `optuna.load_study(study_name=..., storage=<the database URL>)`."""
    import optuna

    kwargs: dict[str, Any] = {"connect_args": {"timeout": 30}} if url.startswith("sqlite") else {"pool_pre_ping": True}
    return optuna.storages.RDBStorage(url, engine_kwargs=kwargs)
