"""Tables of tuning: jobs, every evaluated point, and versioned payload-scheduled gains."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Float, ForeignKey, Index, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.db.models import Base, utcnow


class TuningJob(Base):
    __tablename__ = "tuning_jobs"
    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    ended_at: Mapped[datetime | None]
    # queued running completed cancelled failed interrupted
    status: Mapped[str] = mapped_column(String(16), index=True)
    status_reason: Mapped[str | None] = mapped_column(Text)
    operator: Mapped[str] = mapped_column(String(64))
    kind: Mapped[str] = mapped_column(String(16))
    controller: Mapped[str] = mapped_column(String(16))
    spec: Mapped[dict[str, Any]]
    points_total: Mapped[int] = mapped_column(Integer)
    points_done: Mapped[int] = mapped_column(Integer, default=0)
    elapsed_s: Mapped[float | None] = mapped_column(Float)
    study_name: Mapped[str | None] = mapped_column(String(64))
    result: Mapped[dict[str, Any] | None] = mapped_column(JSON)


class TuningPoint(Base):
    """One evaluated run: its gains, payload and plant draw, and its scores on the measured angle."""

    __tablename__ = "tuning_points"
    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("tuning_jobs.id", ondelete="CASCADE"))
    idx: Mapped[int] = mapped_column(Integer)
    candidate: Mapped[int] = mapped_column(Integer)
    trial: Mapped[int | None] = mapped_column(Integer)
    gains: Mapped[dict[str, Any]]
    payload_kg: Mapped[float] = mapped_column(Float)
    draw: Mapped[int | None] = mapped_column(Integer)
    plant: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    nu: Mapped[float | None] = mapped_column(Float)
    omega: Mapped[float | None] = mapped_column(Float)
    j: Mapped[float | None] = mapped_column(Float)
    rms_error_deg: Mapped[float | None] = mapped_column(Float)
    max_error_deg: Mapped[float | None] = mapped_column(Float)
    __table_args__ = (Index("ix_tuning_points_job_idx", "job_id", "idx", unique=True),)


class GainScheduleRecord(Base):
    """Payload -> gains of one controller; a new version for each change, the old ones kept."""

    __tablename__ = "gain_schedules"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64))
    version: Mapped[int] = mapped_column(Integer)
    controller: Mapped[str] = mapped_column(String(16))
    points: Mapped[dict[str, Any]]  # {"payloads_kg": [...], "gains": [{...}, ...]}
    source_job_id: Mapped[int | None] = mapped_column(ForeignKey("tuning_jobs.id", ondelete="SET NULL"))
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    __table_args__ = (UniqueConstraint("name", "version", name="uq_gain_schedules_name_version"),)
