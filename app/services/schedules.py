"""Payload-scheduled gains: stored and versioned (a new version for each save under a name), made by hand
or from a finished tuning job's best gains per payload, checked through pamcore.gain_schedule."""

from __future__ import annotations

from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.db.tuning import GainScheduleRecord, TuningJob
from app.schemas.tuning import ScheduleIn
from app.services.errors import Invalid, NotFound
from pamcore.controllers.gains import with_changes
from pamcore.controllers.registry import controller_class
from pamcore.gain_schedule import GainSchedule
from pamcore.params import ParameterError


def _record_dict(r: GainScheduleRecord) -> dict[str, Any]:
    return {
        "id": r.id,
        "name": r.name,
        "version": r.version,
        "controller": r.controller,
        "payloads_kg": r.points["payloads_kg"],
        "gains": r.points["gains"],
        "slew_s": r.points.get("slew_s", 1.0),
        "source_job_id": r.source_job_id,
        "created_by": r.created_by,
        "created_at": r.created_at,
    }


def best_per_payload(job: TuningJob, metric: str) -> tuple[str, list[tuple[float, dict[str, float | None]]]]:
    """(controller, [(payload, full gains)]) of a finished grid or robust job."""
    if job.status != "completed" or job.result is None:
        raise Invalid("from_job", f"tuning job {job.id} is {job.status}, not completed")
    result = job.result
    base = result.get("base_gains", {})
    if result["kind"] == "grid":
        if metric != "j":
            raise Invalid("metric", "a grid job has its J optimum per payload (metric j)")
        rows = [(p["payload_kg"], p["best"]["j"]["gains"]) for p in result["per_payload"]]
    elif result["kind"] == "robust":
        if metric == "worst_j":
            raise Invalid("metric", "a robust job's worst case is over all payloads; per payload it has mean J")
        rows = [(p["payload_kg"], p["gains"]) for p in result["best_per_payload"]]
    else:
        raise Invalid("from_job", "an optuna job has one optimum over its payloads, not one per payload")
    return job.controller, [(float(m), {**base, **g}) for m, g in rows]


class ScheduleService:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self.sessions = sessions

    def save(self, user: Principal, spec: ScheduleIn) -> dict[str, Any]:
        rows: list[tuple[float, dict[str, float | None]]]
        with self.sessions.begin() as s:
            if spec.from_job is not None:
                job = s.get(TuningJob, spec.from_job)
                if job is None:
                    raise NotFound(f"tuning job {spec.from_job}")
                controller, rows = best_per_payload(job, spec.metric)
            else:
                assert spec.controller is not None and spec.points is not None
                controller = spec.controller
                rows = [(p.payload_kg, dict(p.gains)) for p in spec.points]
            rows.sort(key=lambda r: r[0])
            cls = controller_class(controller)
            try:
                gains = tuple(with_changes(cls.gains_type(), g) for _, g in rows)
                checked = GainSchedule(payloads_kg=tuple(m for m, _ in rows), gains=gains, slew_s=spec.slew_s)
            except ParameterError as exc:
                raise Invalid(f"points.{exc.field}", exc.reason) from None
            last = s.scalar(select(func.max(GainScheduleRecord.version)).where(GainScheduleRecord.name == spec.name))
            record = GainScheduleRecord(
                name=spec.name,
                version=(last or 0) + 1,
                controller=controller,
                points={
                    "payloads_kg": list(checked.payloads_kg),
                    "gains": [cls(g).describe_gains() for g in checked.gains],
                    "slew_s": checked.slew_s,
                },
                source_job_id=spec.from_job,
                created_by=user.username,
            )
            s.add(record)
            s.flush()
            return _record_dict(record)

    def latest(self) -> list[dict[str, Any]]:
        with self.sessions() as s:
            newest = (
                select(GainScheduleRecord.name, func.max(GainScheduleRecord.version).label("v"))
                .group_by(GainScheduleRecord.name)
                .subquery()
            )
            rows = s.scalars(
                select(GainScheduleRecord)
                .join(newest, (GainScheduleRecord.name == newest.c.name) & (GainScheduleRecord.version == newest.c.v))
                .order_by(GainScheduleRecord.name)
            )
            return [_record_dict(r) for r in rows]

    def versions(self, name: str) -> list[dict[str, Any]]:
        with self.sessions() as s:
            rows = list(
                s.scalars(
                    select(GainScheduleRecord)
                    .where(GainScheduleRecord.name == name)
                    .order_by(GainScheduleRecord.version)
                )
            )
        if not rows:
            raise NotFound(f"gain schedule {name!r}")
        return [_record_dict(r) for r in rows]

    def schedule(self, name: str, version: int | None = None) -> GainSchedule:
        """The pamcore schedule of a stored version (the latest by default), for the control process."""
        rows = self.versions(name)
        row = rows[-1] if version is None else next((r for r in rows if r["version"] == version), None)
        if row is None:
            raise NotFound(f"gain schedule {name!r} version {version}")
        cls = controller_class(row["controller"])
        gains = tuple(with_changes(cls.gains_type(), g) for g in row["gains"])
        return GainSchedule(payloads_kg=tuple(row["payloads_kg"]), gains=gains, slew_s=row["slew_s"])
