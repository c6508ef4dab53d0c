"""Runs: start, list, read, export, and the bookkeeping of runs a crash interrupted."""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.control.shared import commands as c
from app.control.shared.ring import INDEX, TelemetryRing
from app.control.shared.safety import State
from app.control.web.client import ControlUnavailable
from app.db import models as m
from app.schemas.api import PreviewIn, RunCreate
from app.schemas.motion import LiftHoldReturnSpec, trajectory_from_record
from app.schemas.telemetry import UNITS
from app.services.admission import Admission, admit
from app.services.control import ControlService, check_gains, check_holdable
from app.services.errors import Invalid, NotFound
from app.services.mcap_export import mcap_pieces
from app.services.presence import PresenceWatch
from app.services.preview import preview, preview_run
from app.services.recorder import RECORDED, chunk, load_samples, run_metrics
from app.services.schedules import ScheduleService
from pamcore.gain_schedule import GainSchedule
from pamcore.metrics import W_NU, W_OMEGA, combined_score

log = logging.getLogger("pamlab.runs")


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


class RunService:
    def __init__(self, sessions: sessionmaker[Session], control: ControlService, dt: float) -> None:
        self.sessions = sessions
        self.control = control
        self.dt = dt
        self._unconfirmed: dict[int, int] = {}  # envelope id of a start not acknowledged in time -> run id
        self._lock = threading.Lock()
        self.presence: PresenceWatch | None = None
        self.schedules: ScheduleService | None = None
        self._admission: Admission | None = None

    @property
    def admission(self) -> Admission:
        """Simulation of a run before it starts, on the active plant model (app/services/admission.py)."""
        if self._admission is None:
            self._admission = Admission.for_loop(self.control.client.config, self.dt)
        return self._admission

    @admission.setter
    def admission(self, admission: Admission) -> None:
        self._admission = admission

    def preview(self, body: PreviewIn) -> dict[str, Any]:
        """The editor's preview, with the admission's prediction of the run when a controller is named."""
        return preview_run(self.admission, body)

    def create(self, user: Principal, spec: RunCreate) -> dict[str, Any]:
        request = spec.model_dump(mode="json")
        try:
            check_gains(spec.controller, spec.gains)
            self._check_holdable(spec)
        except Invalid as exc:
            self.control.audit_invalid(user, "start_run", request, exc)
            raise
        trajectory = spec.trajectory.to_pamcore()
        try:
            schedule, schedule_named = self._schedule(spec)
            # the model's say on how the arm will move, before anything is stored or sent
            admit(self.admission, spec, schedule)
        except Invalid as exc:
            self.control.audit_invalid(user, "start_run", request, exc)
            raise
        with self.sessions.begin() as session:
            run = m.Run(
                status="pending",
                operator=user.username,
                controller=spec.controller,
                gains=spec.gains,
                trajectory=spec.trajectory.model_dump(mode="json"),
                payload_kg=spec.payload_kg,
                sample_count=0,
                feed_payload_estimate=spec.feed_payload_estimate,
                schedule=schedule_named,
            )
            session.add(run)
            session.flush()
            run_id = run.id
        if spec.presence_session is not None and self.presence is not None:
            self.presence.watch(run_id, spec.presence_session)
        try:
            self.control.command(
                user,
                "start_run",
                {**request, "run_id": run_id},
                c.StartRun(
                    run_id,
                    trajectory,
                    spec.controller,
                    spec.gains,
                    spec.payload_kg,
                    user.username,
                    feed_estimate=spec.feed_payload_estimate,
                    schedule=schedule,
                    position_rate_rad_s=(
                        math.radians(spec.position_rate_deg_s) if spec.position_rate_deg_s is not None else None
                    ),
                ),
            )
        except ControlUnavailable as exc:
            if exc.envelope_id is None:  # never reached the loop: nothing to keep
                self._delete(run_id)
                raise
            # sent, but not acknowledged in time: the loop may still start it, so the run is kept
            # and settled by what the loop says (its ack, its run_started, or its death)
            with self._lock:
                self._unconfirmed[exc.envelope_id] = run_id
            self._set_status(run_id, "pending", f"start not acknowledged in time: {exc}")
            raise
        except Exception:  # refused (wrong state, bad values): the audit keeps the refusal, not a run
            self._delete(run_id)
            raise
        return self.get(run_id, with_events=False)

    def on_message(self, message: c.Ack | c.Event) -> None:
        """Settle runs whose start was not acknowledged in time (the ack reader's thread)."""
        if isinstance(message, c.Ack):
            with self._lock:
                run_id = self._unconfirmed.pop(message.id, None)
            if run_id is not None and not message.ok:
                self._set_status(run_id, "failed", f"not started: {message.error}")
        elif message.kind in (c.EventKind.RUN_STARTED, *c.RUN_ENDS):
            # the service log says how each run went, beside the state changes and commands control.py logs
            log.info(
                "run %s %s by %s: %s",
                message.run_id,
                message.kind.removeprefix("run_"),
                message.actor,
                json.dumps(message.data, default=str),
            )
        elif message.kind == c.EventKind.CONTROL_LOST:
            with self._lock:
                lost, self._unconfirmed = list(self._unconfirmed.values()), {}
            for run_id in lost:
                self._set_status(run_id, "aborted", str(message.data.get("reason")))

    def _delete(self, run_id: int) -> None:
        with self.sessions.begin() as session:
            run = session.get(m.Run, run_id)
            if run is not None:
                session.delete(run)

    def _set_status(self, run_id: int, status: str, reason: str) -> None:
        with self.sessions.begin() as session:
            run = session.get(m.Run, run_id)
            if run is not None and run.status in ("pending", "running"):
                run.status = status
                run.status_reason = reason
                if status != "pending":
                    run.ended_at = datetime.now(UTC)

    def _schedule(self, spec: RunCreate) -> tuple[GainSchedule | None, dict[str, Any] | None]:
        """The stored schedule a run names, checked against the run's controller, and its name and version as
        the run's record keeps it (the version it resolved to, not "the latest")."""
        if spec.schedule is None:
            return None, None
        name, version = spec.schedule.name, spec.schedule.version
        try:
            if self.schedules is None:
                raise NotFound("gain schedules")
            rows = self.schedules.versions(name)
            row = rows[-1] if version is None else next((r for r in rows if r["version"] == version), None)
            if row is None:
                raise NotFound(f"gain schedule {name!r} version {version}")
            if row["controller"] != spec.controller:
                raise Invalid("schedule", f"{name!r} schedules {row['controller']}, not {spec.controller}")
            return self.schedules.schedule(name, row["version"]), {"name": name, "version": row["version"]}
        except NotFound as exc:
            raise Invalid("schedule.name", f"{exc} not found") from None

    @staticmethod
    def _check_holdable(spec: RunCreate) -> None:
        _, highest = spec.trajectory.to_pamcore().angle_range()
        check_holdable(highest, spec.payload_kg)

    def search(self, query: RunQuery) -> dict[str, Any]:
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
        with self.sessions() as session:
            total = session.scalar(select(func.count()).select_from(m.Run).where(*filters)) or 0
            runs = session.scalars(
                select(m.Run).where(*filters).order_by(m.Run.id.desc()).limit(query.limit).offset(query.offset)
            ).all()
            items = [self._out(r) for r in runs]
        return {"items": items, "total": total, "limit": query.limit, "offset": query.offset}

    def get(self, run_id: int, with_events: bool = True) -> dict[str, Any]:
        with self.sessions() as session:
            run = session.get(m.Run, run_id)
            if run is None:
                raise NotFound(f"run {run_id}")
            out = self._out(run)
            if with_events:
                events = session.scalars(select(m.Event).where(m.Event.run_id == run_id).order_by(m.Event.id)).all()
                out["events"] = [self._event_out(e, run) for e in events]
        return out

    def _event_out(self, event: m.Event, run: m.Run) -> dict[str, Any]:
        t_s = None
        if event.tick is not None and run.start_tick is not None:
            t_s = (event.tick - run.start_tick) * self.dt
        return {
            "id": event.id,
            "at": event.at,
            "tick": event.tick,
            "kind": event.kind,
            "actor": event.actor,
            "data": event.data,
            "t_s": t_s,
        }

    @staticmethod
    def _out(run: m.Run) -> dict[str, Any]:
        return {
            k: getattr(run, k)
            for k in (
                "id",
                "status",
                "status_reason",
                "operator",
                "controller",
                "gains",
                "trajectory",
                "payload_kg",
                "created_at",
                "started_at",
                "ended_at",
                "start_tick",
                "end_tick",
                "sample_count",
                "metrics",
                "feed_payload_estimate",
                "schedule",
            )
        }

    def telemetry(self, run_id: int, every: int = 1) -> tuple[list[str], np.ndarray]:
        """Columns (named with their units) and rows, every `every`-th sample."""
        with self.sessions() as session:
            run = session.get(m.Run, run_id)
            if run is None:
                raise NotFound(f"run {run_id}")
            samples = load_samples(session, run_id)[::every]
            start = run.start_tick
        col = {name: i for i, name in enumerate(RECORDED)}
        names = ["t_s", "tick", "wall_s", "state", "seq"]
        columns = [
            (samples[:, col["tick"]] - (start or 0)) * self.dt,
            *(samples[:, col[f]] for f in ("tick", "wall", "state", "seq")),
        ]
        for source, name, scale in UNITS:
            names.append(name)
            columns.append(samples[:, col[source]] * scale)
        return names, np.column_stack(columns) if columns else np.empty((0, 0))

    def telemetry_csv(self, run_id: int, every: int = 1) -> Iterator[str]:
        """The export as CSV text in pieces: a long run is never one long hold of the interpreter."""
        names, rows = self.telemetry(run_id, every)
        return _csv_pieces(names, rows)

    def telemetry_json(self, run_id: int, every: int = 1) -> Iterator[str]:
        """The export as JSON text in pieces ({"run_id", "every", "columns": {name: [values]}})."""
        names, rows = self.telemetry(run_id, every)
        return _json_pieces(run_id, every, names, rows)

    def telemetry_mcap(self, run_id: int) -> Iterator[bytes]:
        """The export as an MCAP file in pieces: every sample, JSON-schema channels per signal group, events."""
        run = self.get(run_id)
        names, rows = self.telemetry(run_id)
        return mcap_pieces(run, names, rows, run["events"], self.dt)

    def warm_up(self) -> None:
        """Run once at start-up what a first start would otherwise pay for: the holding check compiles the
        plant model's numba functions in this process (about a second, holding the GIL, so the live
        telemetry would stall too)."""
        self._check_holdable(RunCreate(payload_kg=10.0, controller="ff+fuzzy"))
        preview(LiftHoldReturnSpec(), 20.0)

    def compare(self, run_ids: list[int], every: int = 20) -> dict[str, Any]:
        """Runs overlaid on the start of their lift, with J of eq 18 over this selection."""
        runs = [self.get(run_id, with_events=False) for run_id in run_ids]
        scored = [r for r in runs if r["metrics"] and r["metrics"].get("nu") and r["metrics"].get("omega")]
        j_by_id: dict[int, float] = {}
        if scored:
            nu = np.array([r["metrics"]["nu"] for r in scored])
            omega = np.array([r["metrics"]["omega"] for r in scored])
            j_by_id = {r["id"]: float(j) for r, j in zip(scored, combined_score(nu, omega), strict=True)}
        out = []
        for run in runs:
            names, rows = self.telemetry(run["id"], every)
            col = {name: i for i, name in enumerate(names)}
            shift = lift_start_s(run["trajectory"])
            metrics = run["metrics"] or {}
            out.append(
                {
                    "id": run["id"],
                    "controller": run["controller"],
                    "payload_kg": run["payload_kg"],
                    "t_s": (rows[:, col["t_s"]] - shift).tolist(),
                    "angle_deg": _finite_list(rows[:, col["angle_deg"]]),
                    "angle_desired_deg": _finite_list(rows[:, col["angle_desired_deg"]]),
                    "nu": metrics.get("nu"),
                    "omega": metrics.get("omega"),
                    "j": j_by_id.get(run["id"]),
                }
            )
        return {"runs": out, "weights": {"nu": W_NU, "omega": W_OMEGA}}

    def mark_interrupted(self, salvaged: np.ndarray | None = None) -> list[int]:
        """Runs left pending or running by a process that died: aborted, keeping what was recorded.

        `salvaged` are the rows the previous control process's ring still held (it outlives a killed web
        process for a few seconds): the samples that had not been flushed yet are stored from them.
        """
        with self.sessions.begin() as session:
            runs = session.scalars(select(m.Run).where(m.Run.status.in_(("pending", "running")))).all()
            for run in runs:
                samples = load_samples(session, run.id)
                recovered = self._recover(session, run.id, samples, salvaged)
                last_stored = int(samples[-1, 0]) if len(samples) else -1
                for transition in _state_changes(salvaged, run.id, last_stored):
                    session.add(transition)
                if recovered:
                    samples = load_samples(session, run.id)
                run.status = "aborted"
                run.status_reason = "the service stopped while the run was in progress"
                run.ended_at = datetime.now(UTC)
                run.sample_count = len(samples)
                run.end_tick = int(samples[-1, 0]) if len(samples) else None
                run.metrics = run_metrics(run, samples, self.dt)
                session.add(
                    m.Event(
                        run_id=run.id,
                        kind="aborted",
                        actor="system",
                        data={"samples_kept": len(samples), "recovered_from_ring": recovered},
                    )
                )
            return [r.id for r in runs]

    @staticmethod
    def _recover(session: Session, run_id: int, stored: np.ndarray, salvaged: np.ndarray | None) -> int:
        if salvaged is None or not len(salvaged):
            return 0
        last = int(stored[-1, 0]) if len(stored) else -1
        rows = salvaged[(salvaged[:, INDEX["run_id"]] == run_id) & (salvaged[:, INDEX["tick"]] > last)]
        if len(rows):
            session.add(chunk(run_id, rows))
        return len(rows)


ORPHAN_REASON = (
    "the orphaned control process held the arm: its web process was gone "
    "(recovered from its telemetry ring by the next start)"
)


def _state_changes(salvaged: np.ndarray | None, run_id: int, after_tick: int) -> list[m.Event]:
    """The state changes the previous control process made after `after_tick` while `run_id` was its run
    (or the last run it had), read from its ring: the events it sent died with its web process."""
    if salvaged is None or len(salvaged) < 2:
        return []
    rows = salvaged[np.argsort(salvaged[:, INDEX["tick"]], kind="stable")]
    ids = rows[:, INDEX["run_id"]]
    # each row's run: its own, or the last one before it (a run ends as the loop holds)
    owner = np.maximum.accumulate(np.where(ids > 0, np.arange(len(ids)), -1))
    owner_run = np.where(owner >= 0, ids[np.maximum(owner, 0)], 0)
    state, tick = rows[:, INDEX["state"]], rows[:, INDEX["tick"]]
    changed = np.nonzero(state[1:] != state[:-1])[0] + 1
    return [
        m.Event(
            run_id=run_id,
            at=datetime.fromtimestamp(float(rows[k, INDEX["wall"]]), UTC),
            tick=int(tick[k]),
            kind="state",
            actor="control",
            data={
                "old": State(int(state[k - 1])).name,
                "new": State(int(state[k])).name,
                "reason": ORPHAN_REASON,
                "recovered_from_ring": True,
            },
        )
        for k in changed
        if tick[k] > after_tick and owner_run[k - 1] == run_id
    ]


def note_ring(sessions: sessionmaker[Session], current: str) -> None:
    """The ring a restarted control process writes to, for the recovery after a web-process crash."""
    with sessions.begin() as session:
        state = session.get(m.ServiceState, "telemetry_ring")
        if state is None:
            session.add(m.ServiceState(name="telemetry_ring", value=current))
        else:
            state.value = current


def previous_ring(sessions: sessionmaker[Session], current: str) -> np.ndarray | None:
    """Rows still held by the ring of the service's previous start, and note this start's ring."""
    with sessions.begin() as session:
        state = session.get(m.ServiceState, "telemetry_ring")
        previous = state.value if state is not None else None
        if state is None:
            session.add(m.ServiceState(name="telemetry_ring", value=current))
        else:
            state.value = current
    if previous is None:
        return None
    try:
        ring = TelemetryRing(previous)
    except FileNotFoundError:
        return None  # its control process has exited and taken the ring with it
    try:
        return ring.history()
    finally:
        ring.close()


def discard_ring(name: str) -> None:
    """The previous start's ring, once read and its control process gone (an orphan leaves it behind)."""
    try:
        ring = TelemetryRing(name)
    except FileNotFoundError:
        return
    ring.close(unlink=True)


EXPORT_PIECE_ROWS = 5000


def _csv_pieces(names: list[str], rows: np.ndarray) -> Iterator[str]:
    """CSV with the wall time twice: as ISO 8601 UTC (what a spreadsheet or Grafana reads as a time) and as
    Unix seconds to the microsecond; `t_s` is the seconds from the run's start."""
    wall = names.index("wall_s") if "wall_s" in names else -1
    header = list(names)
    if wall >= 0:
        header.insert(wall, "time_utc")
    buffer = io.StringIO()
    csv.writer(buffer).writerow(header)
    yield buffer.getvalue()
    for start in range(0, len(rows), EXPORT_PIECE_ROWS):
        buffer = io.StringIO()
        writer = csv.writer(buffer)
        for row in rows[start : start + EXPORT_PIECE_ROWS]:
            # wall time to the microsecond; the rest with the 10 significant digits a float64 sample carries
            cells = [
                "" if not math.isfinite(v) else (f"{v:.6f}" if k == wall else f"{v:.10g}") for k, v in enumerate(row)
            ]
            if wall >= 0:
                cells.insert(wall, iso_utc(float(row[wall])))
            writer.writerow(cells)
        yield buffer.getvalue()


def iso_utc(wall_s: float) -> str:
    """Unix seconds as ISO 8601 UTC to the microsecond (2026-12-12T03:28:59.486123Z)."""
    if not math.isfinite(wall_s):
        return ""
    return datetime.fromtimestamp(wall_s, UTC).isoformat(timespec="microseconds").replace("+00:00", "Z")


def _json_pieces(run_id: int, every: int, names: list[str], rows: np.ndarray) -> Iterator[str]:
    yield json.dumps({"run_id": run_id, "every": every})[:-1] + ', "columns": {'
    for i, name in enumerate(names):
        yield ("" if i == 0 else ", ") + json.dumps(name) + ": ["
        column = rows[:, i] if rows.size else np.empty(0)
        for start in range(0, len(column), EXPORT_PIECE_ROWS):
            piece = json.dumps(_finite_list(column[start : start + EXPORT_PIECE_ROWS]), allow_nan=False)[1:-1]
            yield ("" if start == 0 else ", ") + piece
        yield "]"
    yield "}}"


def _finite_list(values: np.ndarray) -> list[float | None]:
    return [None if not math.isfinite(v) else float(v) for v in values]


def lift_start_s(trajectory_record: dict[str, Any]) -> float:
    """Where runs are aligned for comparison: the start of the lift, or the start of the run."""
    phases = trajectory_from_record(trajectory_record).phases
    return next((p.start_s for p in phases if p.name == "lift"), 0.0)
