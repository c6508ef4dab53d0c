"""Runs: start (admitted by simulation), list, read, export. The bookkeeping of runs a crash interrupted is in
app/services/run_recovery.py, the search filters and the comparison in app/services/run_queries.py."""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import threading
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.control.shared import commands as c
from app.control.web.client import ControlUnavailable
from app.db import models as m
from app.schemas.api import PreviewIn, RunCreate
from app.schemas.motion import LiftHoldReturnSpec
from app.schemas.telemetry import UNITS
from app.services.admission import Admission, admit
from app.services.admission_ramps import admit_positioning
from app.services.control import ControlService, check_gains, check_holdable
from app.services.errors import Invalid, NotFound
from app.services.mcap_export import mcap_pieces, state_name
from app.services.presence import PresenceWatch
from app.services.preview import preview, preview_run
from app.services.recorder import RECORDED, load_samples
from app.services.run_queries import RunQuery, compare_runs, finite_list, lift_start_s, run_filters
from app.services.run_recovery import (
    ORPHAN_REASON,
    _state_changes,
    discard_ring,
    mark_interrupted,
    note_ring,
    previous_ring,
)
from app.services.schedules import ScheduleService
from pamcore.gain_schedule import GainSchedule

# what was imported from here before the split by job (app/wiring.py, app/precompile.py, tests)
__all__ = [
    "ORPHAN_REASON",
    "RunQuery",
    "RunService",
    "_state_changes",
    "discard_ring",
    "iso_utc",
    "lift_start_s",
    "load_samples",
    "note_ring",
    "preview",
    "previous_ring",
]

log = logging.getLogger("pamlab.runs")
WARM_UP_TRAJECTORY = LiftHoldReturnSpec(rest_s=0.2, lift_s=3.0, hold_s=0.2, return_s=3.0, final_rest_s=0.2)


class RunService:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        control: ControlService,
        dt: float,
        *,
        presence: PresenceWatch | None = None,
        schedules: ScheduleService | None = None,
    ) -> None:
        self.sessions = sessions
        self.control = control
        self.dt = dt
        self._unconfirmed: dict[int, int] = {}  # envelope id of a start not acknowledged in time -> run id
        self._lock = threading.Lock()
        self.presence = presence  # holds a panel-started run whose panel is gone (app/wiring.py builds it)
        self.schedules = schedules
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
            # and so is the ramp that first brings the arm to the run's start, from where it is now
            admit_positioning(self.admission, spec, self.control.newest_angle_deg(), schedule)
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
        filters = run_filters(query)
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
                "source_run_id",
                "twin_residual_deg",
                "twin_model",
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
        # and the admission's closed-loop kernel, or the first run's start compiles it (a minute, loaded)
        self.admission.predict("ff+fuzzy", {}, WARM_UP_TRAJECTORY.to_pamcore(), 10.0)

    def mark_interrupted(self, salvaged: np.ndarray | None = None) -> list[int]:
        """Runs left pending or running by a process that died: aborted, keeping what was recorded
        (app/services/run_recovery.py)."""
        return mark_interrupted(self.sessions, self.dt, salvaged)

    def compare(self, run_ids: list[int], every: int = 20) -> dict[str, Any]:
        """Runs overlaid on the start of their lift, with J of eq 18 over this selection."""
        runs = [self.get(run_id, with_events=False) for run_id in run_ids]
        return compare_runs(runs, lambda run_id: self.telemetry(run_id, every))


EXPORT_PIECE_ROWS = 5000


def _csv_pieces(names: list[str], rows: np.ndarray) -> Iterator[str]:
    """CSV with the wall time twice: as ISO 8601 UTC (what a spreadsheet or Grafana reads as a time) and as
    Unix seconds to the microsecond; `t_s` is the seconds from the run's start."""
    wall = names.index("wall_s") if "wall_s" in names else -1
    state = names.index("state") if "state" in names else -1
    header = list(names)
    if state >= 0:
        header.insert(state + 1, "state_name")  # beside the number: IDLE, HOLD, ... (mcap_export.state_name)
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
            if state >= 0:
                cells.insert(state + 1, state_name(float(row[state])))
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
            piece = json.dumps(finite_list(column[start : start + EXPORT_PIECE_ROWS]), allow_nan=False)[1:-1]
            yield ("" if start == 0 else ", ") + piece
        yield "]"
    yield "}}"
