"""What a start learns from the previous one: latched after an unclean end, refused beside a live one; the
orphan asked to leave; its state changes read from its ring."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from app.control.shared.ring import FIELDS, INDEX
from app.control.shared.safety import State
from app.db.engine import make_engine, migrate, session_factory
from app.services import takeover
from app.services.runs import ORPHAN_REASON, _state_changes


@pytest.fixture
def sessions(tmp_path: Path) -> Any:
    url = f"sqlite:///{tmp_path / 't.db'}"
    migrate(url)
    engine = make_engine(url)
    yield session_factory(engine)
    engine.dispose()


def test_a_start_after_an_unclean_end_is_latched_and_after_a_clean_one_is_not(sessions: Any) -> None:
    assert takeover.begin(sessions) == takeover.Takeover(None)  # a new database: nothing happened before
    # this start ended without end(): kill -9, a crash
    after_crash = takeover.begin(sessions)
    assert after_crash.latched_reason is not None and "ended without shutting down" in after_crash.latched_reason
    assert after_crash.orphan_pid is None  # no control process was noted, none is alive
    takeover.end(sessions)
    assert takeover.begin(sessions).latched_reason is None


def test_a_start_beside_a_live_service_on_the_same_database_is_refused(sessions: Any) -> None:
    takeover.begin(sessions)
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)", "serve"])
    deadline = time.monotonic() + 10.0
    while "serve" not in takeover._command_line(other.pid):  # empty for a moment after the fork
        assert time.monotonic() < deadline
        time.sleep(0.01)
    try:
        with sessions.begin() as session:
            note = takeover._read(session)
            assert note is not None
            takeover._write(session, {**note, "web_pid": other.pid})
        with pytest.raises(takeover.ServiceBusy, match=f"pid {other.pid}"):
            takeover.begin(sessions)
    finally:
        other.kill()
        other.wait()
    assert takeover.begin(sessions).latched_reason is not None  # gone now: an unclean end, latched


def test_an_orphan_that_ignores_sigterm_is_killed() -> None:
    stubborn = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('ready', flush=True); "
            "time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert stubborn.stdout is not None and stubborn.stdout.readline().strip() == "ready"  # SIGTERM now ignored
    try:
        started = time.monotonic()
        assert takeover.stop_orphan(stubborn.pid) or stubborn.poll() is not None
        assert stubborn.wait(5) == -9
        assert time.monotonic() - started >= takeover.ORPHAN_EXIT_S - 0.1  # SIGTERM was given its time
    finally:
        if stubborn.poll() is None:
            stubborn.kill()


def test_the_orphans_hold_is_read_from_its_ring_for_its_run() -> None:
    rows = np.zeros((10, len(FIELDS)))
    rows[:, INDEX["tick"]] = np.arange(100, 110)
    rows[:, INDEX["wall"]] = 1.7e9 + np.arange(10) * 1e-3
    rows[:, INDEX["run_id"]] = [7, 7, 7, 7, 7, 0, 0, 0, 0, 0]  # the run ended as the loop held
    rows[:, INDEX["state"]] = [State.RUNNING] * 5 + [State.HOLD] * 4 + [State.FAULT]
    changes = _state_changes(rows[::-1].copy(), 7, after_tick=102)  # any order: sorted by tick
    assert [(e.tick, e.data["old"], e.data["new"]) for e in changes] == [
        (105, "RUNNING", "HOLD"),
        (109, "HOLD", "FAULT"),
    ]
    assert all(e.run_id == 7 and e.data["reason"] == ORPHAN_REASON for e in changes)
    assert [e.tick for e in _state_changes(rows, 7, after_tick=105)] == [109]  # stored already: not again
    assert _state_changes(rows, 8, after_tick=0) == []  # another run's
    assert _state_changes(None, 7, after_tick=0) == []
