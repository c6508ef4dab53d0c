"""Runs a crash interrupted: marked aborted with what was recorded and what the previous control
process's telemetry ring still held, and the ring a start hands to the next (README: a start after an
unclean end)."""

from __future__ import annotations

from datetime import UTC, datetime

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.control.shared.ring import INDEX, TelemetryRing
from app.control.shared.safety import State
from app.db import models as m
from app.services.recorder import chunk, load_samples, run_metrics


def mark_interrupted(sessions: sessionmaker[Session], dt: float, salvaged: np.ndarray | None = None) -> list[int]:
    """Runs left pending or running by a process that died: aborted, keeping what was recorded.

    `salvaged` are the rows the previous control process's ring still held (it outlives a killed web
    process for a few seconds): the samples that had not been flushed yet are stored from them.
    """
    with sessions.begin() as session:
        runs = session.scalars(select(m.Run).where(m.Run.status.in_(("pending", "running")))).all()
        for run in runs:
            samples = load_samples(session, run.id)
            recovered = _recover(session, run.id, samples, salvaged)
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
            run.metrics = run_metrics(run, samples, dt)
            session.add(
                m.Event(
                    run_id=run.id,
                    kind="aborted",
                    actor="system",
                    data={"samples_kept": len(samples), "recovered_from_ring": recovered},
                )
            )
        return [r.id for r in runs]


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
