"""Tables of the run database."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any, ClassVar

from sqlalchemy import JSON, Boolean, DateTime, Float, ForeignKey, Index, Integer, LargeBinary, String, Text, false
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column


def utcnow() -> datetime:
    return datetime.now(UTC)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, datetime: DateTime(timezone=True)}


class User(Base):
    __tablename__ = "users"
    # ids are never reused (SQLite would give a removed last row's id to the next user): a token names its
    # user by id, and a user removed and added again under the same name is another user
    __table_args__ = ({"sqlite_autoincrement": True},)
    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(256))
    role: Mapped[str] = mapped_column(String(16))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    # in every token of the user; raised by a password or role change and by "sign out everywhere", which
    # so ends every token signed before
    token_version: Mapped[int] = mapped_column(Integer, default=0, server_default="0")


class Run(Base):
    __tablename__ = "runs"
    id: Mapped[int] = mapped_column(primary_key=True)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    ended_at: Mapped[datetime | None]
    status: Mapped[str] = mapped_column(String(16), index=True)  # pending running completed stopped aborted failed
    status_reason: Mapped[str | None] = mapped_column(Text)
    operator: Mapped[str] = mapped_column(String(64))
    controller: Mapped[str] = mapped_column(String(16), index=True)
    gains: Mapped[dict[str, Any]]
    trajectory: Mapped[dict[str, Any]]
    payload_kg: Mapped[float] = mapped_column(Float, index=True)
    start_tick: Mapped[int | None] = mapped_column(Integer)
    end_tick: Mapped[int | None] = mapped_column(Integer)
    sample_count: Mapped[int] = mapped_column(Integer, default=0)
    metrics: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    feed_payload_estimate: Mapped[bool] = mapped_column(Boolean, default=False, server_default=false())
    schedule: Mapped[dict[str, Any] | None] = mapped_column(JSON)  # {name, version} of a stored gain schedule
    # a replay (app/services/replay.py): the recorded run it was made from
    source_run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id"), index=True)
    # the twin's open-loop replay of the run: angle RMS [deg] and the model ({name, version}) it was of,
    # computed once after the run ended (app/services/twin_residuals.py); None until then
    twin_residual_deg: Mapped[float | None] = mapped_column(Float)
    twin_model: Mapped[dict[str, Any] | None] = mapped_column(JSON)


class TelemetryChunk(Base):
    """Consecutive 1-kHz samples of a run: float64 columns, zlib-compressed."""

    __tablename__ = "telemetry_chunks"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"))
    first_tick: Mapped[int] = mapped_column(Integer)
    count: Mapped[int] = mapped_column(Integer)
    columns: Mapped[str] = mapped_column(Text)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    __table_args__ = (Index("ix_telemetry_run_tick", "run_id", "first_tick"),)


class Event(Base):
    __tablename__ = "events"
    id: Mapped[int] = mapped_column(primary_key=True)
    run_id: Mapped[int | None] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), index=True)
    at: Mapped[datetime] = mapped_column(default=utcnow)
    tick: Mapped[int | None] = mapped_column(Integer)
    kind: Mapped[str] = mapped_column(String(32))
    actor: Mapped[str] = mapped_column(String(64))
    data: Mapped[dict[str, Any]]


class Preset(Base):
    __tablename__ = "presets"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    controller: Mapped[str] = mapped_column(String(16))
    gains: Mapped[dict[str, Any]]
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class AuditEntry(Base):
    __tablename__ = "audit_log"
    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow, index=True)
    actor: Mapped[str] = mapped_column(String(64))
    action: Mapped[str] = mapped_column(String(64))
    request: Mapped[dict[str, Any]]
    outcome: Mapped[str] = mapped_column(String(16))  # applied refused invalid error
    detail: Mapped[str | None] = mapped_column(Text)


class Secret(Base):
    __tablename__ = "secrets"
    name: Mapped[str] = mapped_column(String(32), primary_key=True)
    value: Mapped[str] = mapped_column(Text)


class ServiceState(Base):
    """What one start of the service leaves for the next (the control process's telemetry ring)."""

    __tablename__ = "service_state"
    name: Mapped[str] = mapped_column(String(32), primary_key=True)
    value: Mapped[str] = mapped_column(Text)
