"""What one start of the service learns from the previous one, and how it takes the arm over.

Each start notes itself in the database (service_state "service": the web process's pid, its control
process's pid, whether it stopped cleanly). The next start reads that note:
- no note, or a clean stop: the service starts as usual (IDLE on the simulator);
- the previous web process still alive: this start is refused (two services on one database would drive
  two loops);
- an unclean end (kill -9, a crash, a power cut): the new service starts latched in HOLD, so nothing moves
  until an operator has looked at the arm and reset. If the old control process still lives (an orphan
  holding the arm, app/control/proc/process.py), its telemetry ring is read first, for the run's samples and
  state changes, and then it is asked to leave (SIGTERM: its safe exit) before the new control process opens
  the rig, so that one loop alone ever drives the arm.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import models as m

log = logging.getLogger("pamlab.takeover")
NOTE = "service"
ORPHAN_EXIT_S = 5.0  # SIGTERM, then this long for its safe exit, then SIGKILL


class ServiceBusy(RuntimeError):
    """Another pamlab service is running on this database."""


@dataclass(frozen=True)
class Takeover:
    latched_reason: str | None  # why this start begins in HOLD, or None
    orphan_pid: int | None = None  # the previous control process, if it was still holding the arm
    previous_ring: str | None = None  # its telemetry ring, which an orphan leaves behind as it exits


def _read(session: Session) -> dict[str, Any] | None:
    state = session.get(m.ServiceState, NOTE)
    if state is None:
        return None
    try:
        note = json.loads(state.value)
    except ValueError:
        return {}
    return note if isinstance(note, dict) else {}


def _write(session: Session, note: dict[str, Any]) -> None:
    state = session.get(m.ServiceState, NOTE)
    if state is None:
        session.add(m.ServiceState(name=NOTE, value=json.dumps(note)))
    else:
        state.value = json.dumps(note)


def _alive(pid: object) -> bool:
    """A live process (not a zombie waiting for a parent that does not reap it)."""
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status


def _command_line(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def _is_web_process(pid: object) -> bool:
    return isinstance(pid, int) and pid != os.getpid() and _alive(pid) and "serve" in _command_line(pid)


def _is_control_process(pid: object, ring: object) -> bool:
    """The previous control process: alive, spawned by multiprocessing, and its ring still there (it unlinks
    the ring as it exits, so a recycled pid has none)."""
    return (
        isinstance(pid, int)
        and isinstance(ring, str)
        and _alive(pid)
        and "multiprocessing" in _command_line(pid)
        and Path("/dev/shm", ring).exists()
    )


def begin(sessions: sessionmaker[Session]) -> Takeover:
    """Read what the previous start left, refuse to run beside a live one, and note this start."""
    with sessions.begin() as session:
        note = _read(session)
        if note is not None and not note.get("clean", False) and _is_web_process(note.get("web_pid")):
            raise ServiceBusy(
                f"another pamlab service (pid {note['web_pid']}) is running on this database: stop it first"
            )
        _write(session, {"web_pid": os.getpid(), "started": time.time(), "clean": False})
    if note is None or note.get("clean", False):
        return Takeover(None)
    since = note.get("started")
    when = datetime.fromtimestamp(since, UTC).strftime("%Y-%m-%d %H:%M:%S UTC") if isinstance(since, float) else "?"
    reason = (
        f"the previous service (started {when}) ended without shutting down: check the arm, reset, then lower or start"
    )
    pid, ring = note.get("control_pid"), note.get("ring")
    return Takeover(reason, pid if _is_control_process(pid, ring) else None, ring if isinstance(ring, str) else None)


def stop_orphan(pid: int) -> bool:
    """Ask the previous control process to leave (SIGTERM: it writes the safe output as its last act), and
    make sure it has. True when it is gone."""
    for sig, wait_s in ((signal.SIGTERM, ORPHAN_EXIT_S), (signal.SIGKILL, 2.0)):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            return True
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline:
            if not _alive(pid):
                log.warning("the previous control process (pid %d) has left (%s)", pid, sig.name)
                return True
            time.sleep(0.02)
    return not _alive(pid)


def note_control(sessions: sessionmaker[Session], pid: int, ring: str) -> None:
    """The control process now driving the arm, for the next start's takeover."""
    with sessions.begin() as session:
        note = _read(session) or {}
        _write(session, {**note, "control_pid": pid, "ring": ring})


def end(sessions: sessionmaker[Session]) -> None:
    """A clean stop: the next start need not hold."""
    with sessions.begin() as session:
        note = _read(session) or {}
        _write(session, {**note, "clean": True, "control_pid": None})
