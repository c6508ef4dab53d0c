"""Stored plant models: a preset with named overrides, fitted to recorded runs, versioned by name."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, Float, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from app.db.models import Base, utcnow


class PlantModel(Base):
    """One version of a named model. Its plant is `base` with `overrides` (a plant file,
    docs/identification.md); `parameters`, `intervals` and `identifiable` are the fit's, by the names of
    pamcore/identify/parameters.py PARAMETERS. A new fit under the same name is the next version; old ones are kept."""

    __tablename__ = "plant_models"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), index=True)
    version: Mapped[int] = mapped_column(Integer)
    base: Mapped[str] = mapped_column(String(32))
    status: Mapped[str] = mapped_column(String(16), index=True)  # queued running done failed
    error: Mapped[str | None] = mapped_column(Text)
    requested: Mapped[dict[str, Any]]  # {"parameters": [names], "starts", "seed"}: what the job was asked
    runs: Mapped[dict[str, Any]]  # {"fit": [ids], "holdout": [ids]}
    overrides: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    parameters: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    intervals: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    identifiable: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    fit: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    evaluations: Mapped[int | None] = mapped_column(Integer)
    elapsed_s: Mapped[float | None] = mapped_column(Float)
    ran_on: Mapped[str | None] = mapped_column(String(16))  # cluster or process: where the fit ran
    created_by: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    ended_at: Mapped[datetime | None]
    __table_args__ = (UniqueConstraint("name", "version", name="uq_plant_models_name_version"),)
