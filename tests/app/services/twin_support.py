"""Runs in a throwaway database for the twin's tests: simulated by pamcore.sim, stored as the recorder
stores a run (RECORDED columns, metrics), so the services read them as any recorded run."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import models as m
from app.db.engine import make_engine, migrate, session_factory
from app.schemas.motion import LiftHoldReturnSpec
from app.services.recorder import run_metrics
from app.services.replay import _chunks, recorded_rows
from pamcore.controllers import make_controller
from pamcore.plant import PlantParams
from pamcore.sim import SimulationResult, simulate
from pamcore.trajectory import PayloadSchedule

DT = 1e-3
# short lift-hold-return runs: 10 -> 50 deg in 2.5 s (24 deg/s at the quintic's peak), 5 s in all
SHORT = LiftHoldReturnSpec(
    rest_angle_deg=10.0, hold_angle_deg=50.0, rest_s=0.3, lift_s=2.5, hold_s=0.8, return_s=2.5, final_rest_s=0.3
)


def database(tmp_path: Path) -> sessionmaker[Session]:
    url = f"sqlite:///{tmp_path / 'twin.db'}"
    migrate(url)
    return session_factory(make_engine(url))


def simulated(
    plant: PlantParams,
    controller: str,
    payload: PayloadSchedule,
    gains: dict[str, Any] | None = None,
    seed: int = 0,
) -> SimulationResult:
    return simulate(make_controller(controller, gains), SHORT.to_pamcore(), payload, plant=plant, dt=DT, seed=seed)


def store_run(
    sessions: sessionmaker[Session],
    result: SimulationResult,
    payload: PayloadSchedule,
    start_tick: int = 1000,
    trajectory: LiftHoldReturnSpec = SHORT,
) -> int:
    """A completed run of `result` (simulated on `trajectory`), its ticks from start_tick, its payload
    changes as events."""
    rows = recorded_rows(result, payload.initial_kg, 1.7e9)
    rows[:, 0] += start_tick
    with sessions.begin() as session:
        run = m.Run(
            status="completed",
            operator="test",
            controller=result.controller,
            gains={},
            trajectory=trajectory.model_dump(mode="json"),
            payload_kg=payload.initial_kg,
            sample_count=len(rows),
            start_tick=start_tick,
            end_tick=start_tick + len(rows) - 1,
            started_at=datetime.now(UTC),
            ended_at=datetime.now(UTC),
        )
        session.add(run)
        session.flush()
        run.metrics = run_metrics(run, rows, DT)
        session.add_all(_chunks(run.id, rows))
        old = payload.initial_kg
        for change in payload.changes:
            data = {"old_kg": old, "new_kg": change.payload_kg, "ramp_s": change.ramp_s}
            tick = start_tick + int(round(change.time_s / DT))
            session.add(m.Event(run_id=run.id, tick=tick, kind="payload_change", actor="test", data=data))
            old = change.payload_kg
        return int(run.id)
