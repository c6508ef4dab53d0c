"""Tuning jobs and their points in pamlab's database, and Optuna's RDB storage in the same database."""

from __future__ import annotations

import math
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import Table, and_, bindparam, func, insert, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.tuning import TuningJob, TuningPoint
from app.services.errors import Conflict, NotFound

UNFINISHED = ("queued", "running")
POINT_FLOATS = ("payload_kg", "nu", "omega", "j", "rms_error_deg", "max_error_deg")


def _finite(value: Any) -> Any:
    return value if not isinstance(value, float) or math.isfinite(value) else None


def _now() -> datetime:
    return datetime.now(UTC)


class TuningStore:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def create(self, operator: str, spec: dict[str, Any], points_total: int) -> int:
        with self.sessions.begin() as s:
            job = TuningJob(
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
                .values(status="running", started_at=_now(), study_name=study_name)
            )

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
                .values(status=status, status_reason=reason, result=result, ended_at=_now(), elapsed_s=elapsed_s)
            )

    def mark_interrupted(self) -> list[int]:
        """Jobs a stopped service left queued or running: interrupted, with the points they had."""
        with self.sessions.begin() as s:
            ids = list(s.scalars(select(TuningJob.id).where(TuningJob.status.in_(UNFINISHED))))
            if ids:
                s.execute(
                    update(TuningJob)
                    .where(TuningJob.id.in_(ids))
                    .values(status="interrupted", status_reason="the service stopped during the job", ended_at=_now())
                )
        return ids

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
    """Optuna's RDB storage on pamlab's database (SQLite or PostgreSQL), its tables beside pamlab's.

    Optuna's Alembic would read pamlab's alembic_version table as its own, so its check is skipped and the
    schema version of its tables is checked here instead (optuna is pinned to a minor version)."""
    import optuna
    from optuna.storages._rdb import models as optuna_models

    kwargs: dict[str, Any] = {"connect_args": {"timeout": 30}} if url.startswith("sqlite") else {"pool_pre_ping": True}
    storage = optuna.storages.RDBStorage(url, engine_kwargs=kwargs, skip_compatibility_check=True)
    with storage.scoped_session() as session:
        info = optuna_models.VersionInfoModel.find(session)
        if info is None or info.schema_version != optuna_models.SCHEMA_VERSION:
            found = None if info is None else info.schema_version
            raise RuntimeError(f"Optuna tables have schema {found}, this optuna needs {optuna_models.SCHEMA_VERSION}")
    return storage
