"""A recorded run on a model (issue 21): its counterfactual replay, stored as a simulated run, and its twin.

Replay (`POST /api/runs/{id}/replay`): the run's trajectory, payload and payload changes (from its events)
on a plant (a preset or a stored model), under a controller and gains of the caller's choice, simulated by
pamcore.sim.simulate (the simulator itself, so a replay of a simulated run with its own plant, controller,
gains and noise seed is that run again, sample for sample), and stored as a completed run with
`source_run_id` and metrics scored as any recorded run's (app/services/recorder.py run_metrics).

Twin (`GET /api/runs/{id}/twin`): a model's replay of the run's recorded valve commands, open loop
(pamcore/identify/runs.py replay_run, as a fit scores a model), or, `loop=closed`, the run's own controller and
gains on the model; with the residual RMS of angle and pressure per phase of the trajectory.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.control.shared.safety import State
from app.db import models as m
from app.db.plant_models import PlantModel
from app.identify_cli import recorded_run
from app.schemas.models import ReplayIn
from app.schemas.motion import trajectory_from_record
from app.services.audit import AuditLog
from app.services.control import check_gains
from app.services.errors import Conflict, Invalid, NotFound
from app.services.models import stored_plant
from app.services.recorder import RECORDED, load_samples, run_metrics
from pamcore.controllers import make_controller
from pamcore.identify import fit_initial_states, replay_run
from pamcore.params import ParameterError
from pamcore.plant import PlantParams
from pamcore.sim import SimulationResult, simulate
from pamcore.trajectory import PayloadChange, PayloadSchedule, Trajectory

COL = {name: k for k, name in enumerate(RECORDED)}
CHUNK_ROWS = 5000
ENDED = ("completed", "stopped", "aborted", "failed")


def payload_schedule(session: Session, run: m.Run, dt: float) -> PayloadSchedule:
    """The payload the run carried: its initial one, and each payload change its events record while it ran
    (a person getting in or out: a disturbance to the controller's model, which keeps the initial payload)."""
    start = run.start_tick or 0
    events = session.scalars(
        select(m.Event).where(m.Event.run_id == run.id, m.Event.kind == "payload_change").order_by(m.Event.id)
    ).all()
    changes = []
    for event in events:
        if event.tick is None or event.tick < start or (run.end_tick is not None and event.tick > run.end_tick):
            continue
        changes.append(
            PayloadChange(
                (event.tick - start) * dt, float(event.data["new_kg"]), float(event.data.get("ramp_s") or 0.0)
            )
        )
    return PayloadSchedule(float(run.payload_kg), tuple(changes))


def _replay_of(session: Session, run_id: int) -> dict[str, Any] | None:
    """The record of how run_id was made, when it is itself a replay."""
    event = session.scalars(
        select(m.Event).where(m.Event.run_id == run_id, m.Event.kind == "replay").order_by(m.Event.id).limit(1)
    ).first()
    return dict(event.data) if event is not None else None


def recorded_rows(result: SimulationResult, model_payload_kg: float, wall0: float) -> np.ndarray:
    """A simulation as stored samples (RECORDED columns, ticks from 0): what the rig's sensors read, the
    command and its parts, the payload; the terms only the live loop reports are NaN."""
    n = result.t.size
    rows = np.full((n, len(RECORDED)), np.nan)
    _, omega_d, _ = result.trajectory.sample(result.t)
    values = {
        "tick": np.arange(n, dtype=float),
        "t": result.t,
        "wall": wall0 + result.t,
        "state": np.full(n, float(State.RUNNING)),
        "seq": np.zeros(n),
        "theta_d": result.theta_desired,
        "omega_d": omega_d,
        "theta": result.theta_measured,
        "pressure": result.pressure_measured,
        "pressure_d": result.pressure_desired,
        "u": result.u,
        "u_ff": result.u_feedforward,
        "u_fb": result.u_feedback,
        "payload_kg": result.payload_kg,
        "payload_model_kg": np.full(n, model_payload_kg),
        "period_error": np.zeros(n),
    }
    for name, column in values.items():
        if name in COL:
            rows[:, COL[name]] = column
    return rows


def _chunks(run_id: int, rows: np.ndarray) -> list[m.TelemetryChunk]:
    out = []
    for start in range(0, len(rows), CHUNK_ROWS):
        part = np.ascontiguousarray(rows[start : start + CHUNK_ROWS], dtype="<f8")
        out.append(
            m.TelemetryChunk(
                run_id=run_id,
                first_tick=int(part[0, COL["tick"]]),
                count=len(part),
                columns=",".join(RECORDED),
                data=zlib.compress(part.tobytes(), 1),
            )
        )
    return out


def _model_name(model: dict[str, Any]) -> str:
    """A preset by its name, a stored model with the version the replay ran on."""
    return model["name"] if model.get("version") is None else f"{model['name']} v{model['version']}"


def _rms(values: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(values * values))) if values.size else None


class ReplayService:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        dt: float,
        audit: AuditLog | None = None,
        read_run: Callable[[int], dict[str, Any]] | None = None,  # RunService.get: a run as the API shows it
    ) -> None:
        self.sessions = sessions
        self.dt = dt
        self.audit = audit
        self.read_run = read_run

    def _plant(self, name: str, version: int | None) -> tuple[PlantParams, dict[str, Any]]:
        return stored_plant(self.sessions, name, version, "model")

    def replay(self, user: Principal, run_id: int, body: ReplayIn) -> dict[str, Any]:
        """The new run (completed, simulated), as read_run shows it (else {"id"})."""
        request = {"run_id": run_id, **body.model_dump(mode="json")}
        try:
            check_gains(body.controller, body.gains)
            plant, model = self._plant(body.model.name, body.model.version)
            with self.sessions() as session:
                source = session.get(m.Run, run_id)
                if source is None:
                    raise NotFound(f"run {run_id}")
                if source.status not in ENDED:
                    raise Conflict(f"run {run_id} is {source.status}: a replay is of a run that has ended")
                trajectory = trajectory_from_record(source.trajectory)
                schedule = payload_schedule(session, source, self.dt)
                made = _replay_of(session, run_id)
                payload_kg, trajectory_record = float(source.payload_kg), dict(source.trajectory)
        except (Invalid, NotFound, Conflict) as exc:
            if self.audit is not None:
                outcome = "invalid" if isinstance(exc, Invalid) else "refused"
                self.audit.now(user.username, "run_replay", request, outcome, str(exc))
            raise
        seed = body.seed if body.seed is not None else int((made or {}).get("seed", 0))
        controller = make_controller(body.controller, body.gains)
        result = simulate(controller, trajectory, schedule, plant=plant, dt=self.dt, seed=seed)
        new_id = self._store(
            user,
            run_id,
            body,
            controller.describe_gains(),
            trajectory_record,
            payload_kg,
            schedule,
            result,
            {"source_run_id": run_id, "model": model, "seed": seed},
        )
        if self.audit is not None:
            self.audit.now(user.username, "run_replay", request, "applied", f"run {new_id}")
        return self.read_run(new_id) if self.read_run is not None else {"id": new_id}

    def _store(
        self,
        user: Principal,
        source_id: int,
        body: ReplayIn,
        gains: dict[str, float],
        trajectory_record: dict[str, Any],
        payload_kg: float,
        schedule: PayloadSchedule,
        result: SimulationResult,
        made: dict[str, Any],
    ) -> int:
        now = datetime.now(UTC)
        rows = recorded_rows(result, payload_kg, now.timestamp())
        n = len(rows)
        with self.sessions.begin() as session:
            run = m.Run(
                status="completed",
                status_reason=f"replay of run {source_id} on {_model_name(made['model'])}",
                operator=user.username,
                controller=body.controller,
                gains=gains,
                trajectory=trajectory_record,
                payload_kg=payload_kg,
                sample_count=n,
                start_tick=0,
                end_tick=n - 1,
                created_at=now,
                started_at=now,
                ended_at=now + timedelta(seconds=n * self.dt),
                source_run_id=source_id,
            )
            session.add(run)
            session.flush()
            run.metrics = run_metrics(run, rows, self.dt)
            session.add_all(_chunks(run.id, rows))
            session.add(
                m.Event(
                    run_id=run.id,
                    at=now,
                    tick=0,
                    kind="replay",
                    actor=user.username,
                    data={**made, "controller": body.controller, "gains": gains},
                )
            )
            old = schedule.initial_kg
            for change in schedule.changes:
                tick = int(round(change.time_s / self.dt))
                data = {"old_kg": old, "new_kg": change.payload_kg, "ramp_s": change.ramp_s}
                session.add(
                    m.Event(
                        run_id=run.id,
                        at=now + timedelta(seconds=change.time_s),
                        tick=tick,
                        kind="payload_change",
                        actor="replay",
                        data=data,
                    )
                )
                old = change.payload_kg
            return int(run.id)

    # the twin --------------------------------------------------------------------------------------
    def latest_model(self) -> tuple[str, int | None]:
        """The newest stored model with a fit, or paper-sim when there is none."""
        with self.sessions() as session:
            row = session.scalars(
                select(PlantModel).where(PlantModel.status == "done").order_by(PlantModel.id.desc()).limit(1)
            ).first()
        return (row.name, row.version) if row is not None else ("paper-sim", None)

    def twin(
        self, run_id: int, name: str | None, version: int | None, loop: str = "open", every: int = 10
    ) -> dict[str, Any]:
        if name is None:
            if version is not None:
                raise Invalid("version", "a version needs a model name")
            name, version = self.latest_model()
        plant, model = stored_plant(self.sessions, name, version, "model")
        with self.sessions() as session:
            run = session.get(m.Run, run_id)
            if run is None:
                raise NotFound(f"run {run_id}")
            if run.status not in ENDED:
                raise Conflict(f"run {run_id} is {run.status}: its twin is of a run that has ended")
            try:
                recorded = recorded_run(run_id, load_samples(session, run_id), run.start_tick)
            except ParameterError as exc:
                raise Conflict(f"run {run_id} has no twin: {exc.reason}") from None
            trajectory = trajectory_from_record(run.trajectory)
            schedule = payload_schedule(session, run, self.dt)
            controller_name, gains = run.controller, dict(run.gains)
            made = _replay_of(session, run_id)
        if loop == "open":
            z0 = fit_initial_states(plant, [recorded])[0]
            theta, pressure = replay_run(plant, plant.pack(), recorded, z0)
        else:
            seed = int((made or {}).get("seed", 0))
            controller = make_controller(controller_name, gains)
            sim = simulate(controller, trajectory, schedule, plant=plant, dt=recorded.dt, seed=seed)
            n = min(sim.t.size, recorded.t.size)
            theta, pressure = np.full(recorded.t.size, np.nan), np.full(recorded.t.size, np.nan)
            theta[:n], pressure[:n] = sim.theta_measured[:n], sim.pressure_measured[:n]
        return self._twin_out(
            run_id, model, loop, every, recorded.t, recorded.theta, recorded.pressure, theta, pressure, trajectory
        )

    @staticmethod
    def _twin_out(
        run_id: int,
        model: dict[str, Any],
        loop: str,
        every: int,
        t: np.ndarray,
        theta: np.ndarray,
        pressure: np.ndarray,
        twin_theta: np.ndarray,
        twin_pressure: np.ndarray,
        trajectory: Trajectory,
    ) -> dict[str, Any]:
        angle_error = np.degrees(twin_theta - theta)
        pressure_error = (twin_pressure - pressure) / 1e3
        ok = np.isfinite(angle_error) & np.isfinite(pressure_error)
        phases = []
        for phase in trajectory.phases:
            inside = ok & (t >= phase.start_s) & (t < phase.end_s)
            phases.append(
                {
                    "name": phase.name,
                    "start_s": phase.start_s,
                    "end_s": phase.end_s,
                    "angle_rms_deg": _rms(angle_error[inside]),
                    "pressure_rms_kpa": _rms(pressure_error[inside]),
                }
            )

        def series(values: np.ndarray) -> list[float | None]:
            return [float(v) if math.isfinite(v) else None for v in values[::every]]

        return {
            "run_id": run_id,
            "model": {"name": model["name"], "version": model["version"], "base": model["base"]},
            "loop": loop,
            "every": every,
            "t_s": series(t),
            "angle_deg": series(np.degrees(theta)),
            "twin_angle_deg": series(np.degrees(twin_theta)),
            "pressure_kpa": series(pressure / 1e3),
            "twin_pressure_kpa": series(twin_pressure / 1e3),
            "phases": phases,
            "angle_rms_deg": _rms(angle_error[ok]),
            "pressure_rms_kpa": _rms(pressure_error[ok]),
        }
