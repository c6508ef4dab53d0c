"""Queries over the recorded runs: the filters of a search, and runs compared on the start of their lift."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np

from app.db import models as m
from app.schemas.motion import trajectory_from_record
from pamcore.metrics import W_NU, W_OMEGA, combined_score


@dataclass(frozen=True)
class RunQuery:
    controller: str | None = None
    status: str | None = None
    payload_min_kg: float | None = None
    payload_max_kg: float | None = None
    since: datetime | None = None
    until: datetime | None = None
    limit: int = 50
    offset: int = 0


def run_filters(query: RunQuery) -> list[Any]:
    """The WHERE clauses of a search."""
    filters = []
    if query.controller:
        filters.append(m.Run.controller == query.controller)
    if query.status:
        filters.append(m.Run.status == query.status)
    if query.payload_min_kg is not None:
        filters.append(m.Run.payload_kg >= query.payload_min_kg)
    if query.payload_max_kg is not None:
        filters.append(m.Run.payload_kg <= query.payload_max_kg)
    if query.since is not None:
        filters.append(m.Run.created_at >= query.since)
    if query.until is not None:
        filters.append(m.Run.created_at <= query.until)
    return filters


Telemetry = Callable[[int], tuple[list[str], np.ndarray]]  # a run's id -> its columns and rows


def compare_runs(runs: list[dict[str, Any]], telemetry: Telemetry) -> dict[str, Any]:
    """The runs (as RunService.get answers them) overlaid on the start of their lift, with J of eq 18 over
    this selection; `telemetry` gives a run's columns and rows."""
    scored = [r for r in runs if r["metrics"] and r["metrics"].get("nu") and r["metrics"].get("omega")]
    j_by_id: dict[int, float] = {}
    if scored:
        nu = np.array([r["metrics"]["nu"] for r in scored])
        omega = np.array([r["metrics"]["omega"] for r in scored])
        j_by_id = {r["id"]: float(j) for r, j in zip(scored, combined_score(nu, omega), strict=True)}
    out = []
    for run in runs:
        names, rows = telemetry(run["id"])
        col = {name: i for i, name in enumerate(names)}
        shift = lift_start_s(run["trajectory"])
        metrics = run["metrics"] or {}
        out.append(
            {
                "id": run["id"],
                "controller": run["controller"],
                "payload_kg": run["payload_kg"],
                "t_s": (rows[:, col["t_s"]] - shift).tolist(),
                "angle_deg": finite_list(rows[:, col["angle_deg"]]),
                "angle_desired_deg": finite_list(rows[:, col["angle_desired_deg"]]),
                "nu": metrics.get("nu"),
                "omega": metrics.get("omega"),
                "j": j_by_id.get(run["id"]),
            }
        )
    return {"runs": out, "weights": {"nu": W_NU, "omega": W_OMEGA}}


def lift_start_s(trajectory_record: dict[str, Any]) -> float:
    """Where runs are aligned for comparison: the start of the lift, or the start of the run."""
    phases = trajectory_from_record(trajectory_record).phases
    return next((p.start_s for p in phases if p.name == "lift"), 0.0)


def finite_list(values: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(v) else float(v) for v in values]
