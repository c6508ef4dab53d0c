"""The recorder: every sample of every run, and every event, into the database.

It runs on its own thread so database latency never reaches the telemetry pump. Samples are flushed in
compressed chunks every `flush_s`; a run is finalised (metrics, status) once the samples up to its last
tick have arrived.

A database that is down or full loses nothing that is still in this process: samples stay buffered, events
wait in order, and a run's end waits for its event; each is retried (every RETRY_S) until it is stored.
`healthy` is false from a failed write to the next write that succeeds.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import zlib
from collections import deque
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

from app.control.shared import commands as c
from app.control.shared.ring import FIELDS, INDEX
from app.db import models as m
from app.schemas.motion import trajectory_from_record
from pamcore.metrics import score

log = logging.getLogger("pamlab.recorder")

# every ring field but the two a stored run implies: its id, and overruns (period_error shows them)
RECORDED = tuple(name for name in FIELDS if name not in ("run_id", "overrun"))
_COLUMNS = [INDEX[name] for name in RECORDED]
_RECORDED_INDEX = {name: k for k, name in enumerate(RECORDED)}
CURVATURE_CUTOFF_HZ = 5.0
RETRY_S = 0.5  # after a failed write: the database is given this long before the next try
STOP_GRACE_S = 5.0  # at shut-down, how long a database that is down is waited for
# every kind but the once-a-second driver_info (its figures go with a run's start and end, and with a trip)
RECORDED_EVENTS = frozenset(c.EventKind) - {c.EventKind.DRIVER_INFO, c.EventKind.START_FAILED}


def encode(rows: np.ndarray) -> bytes:
    return zlib.compress(np.ascontiguousarray(rows[:, _COLUMNS], dtype="<f8").tobytes(), 1)


def chunk(run_id: int, rows: np.ndarray) -> m.TelemetryChunk:
    """Consecutive ring rows of one run as a stored chunk."""
    return m.TelemetryChunk(
        run_id=run_id,
        first_tick=int(rows[0, INDEX["tick"]]),
        count=len(rows),
        columns=",".join(RECORDED),
        data=encode(rows),
    )


def decode(stored: m.TelemetryChunk) -> np.ndarray:
    """A stored chunk in today's columns (RECORDED), matched by name: a chunk written before a column was
    added reads NaN there, and one it had that is gone is dropped."""
    names = stored.columns.split(",")
    rows = np.frombuffer(zlib.decompress(stored.data), dtype="<f8").reshape(stored.count, len(names))
    if tuple(names) == RECORDED:
        return rows
    out = np.full((stored.count, len(RECORDED)), np.nan)
    for k, name in enumerate(names):
        if name in _RECORDED_INDEX:
            out[:, _RECORDED_INDEX[name]] = rows[:, k]
    return out


def load_samples(session: Session, run_id: int) -> np.ndarray:
    """All stored samples of a run, (n, len(RECORDED)), in tick order."""
    chunks = session.scalars(
        select(m.TelemetryChunk).where(m.TelemetryChunk.run_id == run_id).order_by(m.TelemetryChunk.first_tick)
    ).all()
    if not chunks:
        return np.empty((0, len(RECORDED)))
    return np.concatenate([decode(ch) for ch in chunks])


def run_metrics(run: m.Run, samples: np.ndarray, dt: float) -> dict[str, Any] | None:
    """The paper's scores of a recorded run, on the measured angle (omega on its 5-Hz low-pass)."""
    if len(samples) < 16 or run.start_tick is None:
        return None
    col = {name: i for i, name in enumerate(RECORDED)}
    t = (samples[:, col["tick"]] - run.start_tick) * dt
    theta_d, theta = samples[:, col["theta_d"]], samples[:, col["theta"]]
    ok = np.isfinite(theta_d) & np.isfinite(theta)
    if ok.sum() < 16:
        return None
    phases = trajectory_from_record(run.trajectory).phases
    metrics = score(t[ok], theta_d[ok], theta[ok], phases, curvature_cutoff_hz=CURVATURE_CUTOFF_HZ)
    return metrics.as_dict()


class Recorder:
    def __init__(self, sessions: sessionmaker[Session], dt: float, flush_s: float) -> None:
        self._sessions = sessions
        self._dt = dt
        self._flush_s = flush_s
        self._inbox: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._buffers: dict[int, list[np.ndarray]] = {}
        self._events: deque[c.Event] = deque()  # received, not yet stored: written in order of arrival
        # run id: (last tick, status, reason, when it ended)
        self._finishing: dict[int, tuple[int, str, str | None, float]] = {}
        self._last_tick = -1
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pamlab-recorder", daemon=True)
        self.failures = 0
        self.last_error: str | None = None  # the last failed write's error, until a write succeeds

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def healthy(self) -> bool:
        """False while the database refuses what the recorder writes."""
        return self.last_error is None

    @property
    def backlog(self) -> dict[str, int]:
        """What waits to be stored: events, sample rows, runs to finalise."""
        return {
            "events": len(self._events),
            "samples": sum(len(part) for parts in list(self._buffers.values()) for part in parts),
            "runs_to_finish": len(self._finishing),
        }

    # called from the pump and the ack reader: never block them
    def on_rows(self, rows: np.ndarray) -> None:
        self._inbox.put(("rows", rows))

    def on_message(self, message: c.Event | c.Ack) -> None:
        if isinstance(message, c.Event) and message.kind in RECORDED_EVENTS:
            self._inbox.put(("event", message))

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(STOP_GRACE_S + 5.0)

    def _run(self) -> None:
        next_write = time.monotonic() + self._flush_s
        while True:
            stopping = self._stop.is_set()
            try:
                kind, item = self._inbox.get(timeout=0.05)
                self._take(kind, item)
            except queue.Empty:
                if stopping:
                    break
            if time.monotonic() >= next_write or stopping:
                next_write = time.monotonic() + (self._flush_s if self._write() else RETRY_S)
        deadline = time.monotonic() + STOP_GRACE_S
        while not self._write() and time.monotonic() < deadline:
            time.sleep(RETRY_S)
        if self._events or self._buffers or self._finishing:
            log.error("the database is still unavailable at shut-down; not stored: %s", self.backlog)

    def _take(self, kind: str, item: Any) -> None:
        if kind == "rows":
            rows: np.ndarray = item
            self._last_tick = int(rows[-1, INDEX["tick"]])
            run_ids = rows[:, INDEX["run_id"]]
            for run_id in np.unique(run_ids[run_ids > 0]):
                self._buffers.setdefault(int(run_id), []).append(rows[run_ids == run_id])
            if self._finishing and self.healthy:
                self._write()
            return
        self._events.append(item)
        if self.healthy:
            self._write()

    def _write(self) -> bool:
        """Store what waits, oldest first; True when all of it is stored. A failure keeps everything
        that was not stored for the next try."""
        try:
            while self._events:
                try:
                    self._store_event(self._events[0])
                except DBAPIError:
                    raise
                except Exception:  # this one event cannot be stored, ever: it must not hold up the rest
                    log.exception("recorder: event %s dropped", self._events[0].kind)
                self._events.popleft()
            self._flush_and_finish()
        except DBAPIError as exc:
            self.failures += 1
            if self.last_error is None:
                log.exception("recorder: the database refused a write; retrying every %.1f s", RETRY_S)
            self.last_error = f"{type(exc).__name__}: {exc}"[:300]
            return False
        if self.last_error is not None:
            log.warning("recorder: the database is back; the backlog is stored")
        self.last_error = None
        return True

    def _store_event(self, event: c.Event) -> None:
        with self._sessions.begin() as session:
            if event.run_id is not None and session.get(m.Run, event.run_id) is None:
                log.warning("event %s for unknown run %s", event.kind, event.run_id)
                run_id = None
            else:
                run_id = event.run_id
            session.add(
                m.Event(
                    run_id=run_id,
                    at=datetime.fromtimestamp(event.wall, UTC),
                    tick=event.tick,
                    kind=event.kind,
                    actor=event.actor,
                    data=event.data,
                )
            )
            if event.kind == c.EventKind.RUN_STARTED and run_id is not None:
                run = session.get(m.Run, run_id)
                assert run is not None
                run.status = "running"
                run.gains = event.data.get("gains", run.gains)
                run.started_at = datetime.fromtimestamp(event.wall, UTC)
                run.start_tick = event.tick
        if event.run_id is not None and event.kind == c.EventKind.RUN_COMPLETED:
            self._finishing[event.run_id] = (event.tick, "completed", None, event.wall)
        elif event.run_id is not None and event.kind == c.EventKind.RUN_ENDED:
            status, reason = event.data["status"], event.data.get("reason")
            self._finishing[event.run_id] = (event.tick - 1, status, reason, event.wall)

    def _flush_and_finish(self) -> None:
        if self._buffers:
            with self._sessions.begin() as session:
                for run_id, parts in self._buffers.items():
                    session.add(chunk(run_id, np.concatenate(parts)))
            self._buffers.clear()
        for run_id, (last_tick, status, reason, wall) in list(self._finishing.items()):
            if self._last_tick >= last_tick:
                self.finalise(run_id, status, reason, last_tick, datetime.fromtimestamp(wall, UTC))
                del self._finishing[run_id]  # only once stored: a failed finalise is tried again

    def finalise(
        self, run_id: int, status: str, reason: str | None, last_tick: int | None, ended_at: datetime | None = None
    ) -> None:
        """The run's end, with the time it ended (not the time a database that was down came back)."""
        with self._sessions.begin() as session:
            run = session.get(m.Run, run_id)
            if run is None:
                return
            samples = load_samples(session, run_id)
            run.status = status
            run.status_reason = reason
            run.ended_at = ended_at or datetime.now(UTC)
            run.end_tick = last_tick if last_tick is not None else (int(samples[-1, 0]) if len(samples) else None)
            run.sample_count = len(samples)
            try:
                run.metrics = run_metrics(run, samples, self._dt)
            except Exception:
                log.exception("metrics of run %s failed", run_id)
