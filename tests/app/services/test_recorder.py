"""The recorder through a full database: events wait in order and a run's end is stored once it is back."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import Engine, event, select

from app.control.shared import commands as c
from app.control.shared.ring import FIELDS, INDEX
from app.db import models as m
from app.db.engine import make_engine, migrate, session_factory
from app.schemas.motion import LiftHoldReturnSpec
from app.services.recorder import Recorder
from app.services.runs import load_samples


@dataclass
class FullDisk:
    """SQLite's own "database or disk is full" (SQLITE_FULL), switched on by capping the page count of every
    connection the pool hands out at the pages the file already has."""

    engine: Engine
    full: bool = False

    def __post_init__(self) -> None:
        event.listen(self.engine, "checkout", self._cap)

    def _cap(self, dbapi_connection: Any, _record: Any, _proxy: Any) -> None:
        cursor = dbapi_connection.cursor()
        if self.full:
            pages = cursor.execute("PRAGMA page_count").fetchone()[0]
            cursor.execute(f"PRAGMA max_page_count = {pages}")
        else:
            cursor.execute("PRAGMA max_page_count = 1073741823")
        cursor.close()


def _rows(run_id: int, first_tick: int, n: int) -> np.ndarray:
    rows = np.zeros((n, len(FIELDS)))
    rows[:, INDEX["tick"]] = np.arange(first_tick, first_tick + n)
    rows[:, INDEX["run_id"]] = run_id
    rows[:, INDEX["theta"]] = rows[:, INDEX["theta_d"]] = 0.2
    # random bytes, so that zlib cannot squeeze a chunk into the free space of a page already there
    rows[:, INDEX["pressure"]] = np.random.default_rng(first_tick).uniform(0, 5e5, n)
    return rows


def _wait(predicate: Any, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def _stored_samples(sessions: Any, run_id: int) -> int:
    with sessions() as session:
        return len(load_samples(session, run_id))


@pytest.fixture
def disk(tmp_path: Path) -> Iterator[tuple[FullDisk, Any]]:
    url = f"sqlite:///{tmp_path / 'r.db'}"
    migrate(url)
    engine = make_engine(url)
    yield FullDisk(engine), session_factory(engine)
    engine.dispose()


def test_a_run_ended_while_the_database_was_full_is_stored_when_it_is_back(disk: tuple[FullDisk, Any]) -> None:
    full, sessions = disk
    with sessions.begin() as session:
        run = m.Run(
            status="pending",
            operator="op",
            controller="ff+pid",
            gains={},
            trajectory=LiftHoldReturnSpec().model_dump(mode="json"),
            payload_kg=23.0,
        )
        session.add(run)
        session.flush()
        run_id = run.id
    recorder = Recorder(sessions, 1e-3, 0.05)
    recorder.start()
    try:
        recorder.on_message(c.Event("run_started", 100, 1_700_000_000.0, "op", run_id, {"gains": {"k_p": 1.0}}))
        recorder.on_rows(_rows(run_id, 100, 500))
        _wait(lambda: _stored_samples(sessions, run_id) == 500)
        full.full = True
        recorder.on_rows(_rows(run_id, 600, 4000))
        ended = c.Event("run_ended", 4600, 1_700_000_004.6, "system", run_id, {"status": "aborted", "reason": "estop"})
        recorder.on_message(c.Event("state", 4599, 1_700_000_004.6, "op", run_id, {"old": "RUNNING", "new": "ESTOP"}))
        recorder.on_message(ended)
        _wait(lambda: not recorder.healthy)
        assert recorder.backlog["samples"] == 4000  # kept, to be tried again
        assert _stored_samples(sessions, run_id) == 500
        full.full = False
        _wait(lambda: recorder.healthy and recorder.backlog == {"events": 0, "samples": 0, "runs_to_finish": 0})
    finally:
        recorder.stop()
    with sessions() as session:
        stored = session.get(m.Run, run_id)
        assert stored is not None
        assert (stored.status, stored.status_reason, stored.sample_count) == ("aborted", "estop", 4500)
        assert stored.end_tick == 4599
        # the time it ended, not the time the database came back
        assert stored.ended_at is not None and abs(stored.ended_at.timestamp() - 1_700_000_004.6) < 1e-3
        kinds = session.scalars(select(m.Event.kind).where(m.Event.run_id == run_id).order_by(m.Event.id)).all()
        assert kinds == ["run_started", "state", "run_ended"]
        ticks = load_samples(session, run_id)[:, 0]
        np.testing.assert_array_equal(ticks, np.arange(100, 4600))
    assert recorder.failures >= 1
