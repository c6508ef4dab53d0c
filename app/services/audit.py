"""The audit log: who asked for what change, and how it ended.

Each row is committed before the answer is sent, with two exceptions that go through a queue to a writer
thread that retries until the row is stored, and is flushed when the service stops: late, but never lost.
- the e-stop, which cannot wait for a database;
- a row the database refuses (down, or its disk full): the command it records may already be applied by
  the control process, and the operator's answer must say so, not fail.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from contextvars import ContextVar
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import event, select
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

from app.db import models as m

ANONYMOUS = "-"  # the actor of a request that carried no valid token


def record(
    sessions: sessionmaker[Session],
    actor: str,
    action: str,
    request: dict[str, Any],
    outcome: str,
    detail: str | None = None,
    at: datetime | None = None,
) -> None:
    entry = m.AuditEntry(actor=actor[:64], action=action[:64], request=request, outcome=outcome, detail=detail)
    if at is not None:
        entry.at = at  # an e-stop's row, written after the fact, keeps the time of the e-stop
    with sessions.begin() as session:
        session.add(entry)


@dataclass(frozen=True)
class AuditQuery:
    """Which entries: each filter that is set must hold (times inclusive, names exact)."""

    since: datetime | None = None
    until: datetime | None = None
    actor: str | None = None
    action: str | None = None
    outcome: str | None = None
    limit: int = 100
    offset: int = 0


def audit_log(sessions: sessionmaker[Session], query: AuditQuery) -> list[dict[str, Any]]:
    """The newest entries first."""
    a = m.AuditEntry
    filters = [
        *([a.at >= query.since] if query.since is not None else []),
        *([a.at <= query.until] if query.until is not None else []),
        *([a.actor == query.actor] if query.actor is not None else []),
        *([a.action == query.action] if query.action is not None else []),
        *([a.outcome == query.outcome] if query.outcome is not None else []),
    ]
    with sessions() as session:
        rows = session.scalars(select(a).where(*filters).order_by(a.id.desc()).limit(query.limit).offset(query.offset))
        return [
            {
                "id": a.id,
                "at": a.at,
                "actor": a.actor,
                "action": a.action,
                "request": a.request,
                "outcome": a.outcome,
                "detail": a.detail,
            }
            for a in rows
        ]


_rows_this_request: ContextVar[list[int] | None] = ContextVar("audit_rows_this_request", default=None)


def rows_this_request() -> list[int]:
    """A list that fills with the ids of the audit rows written while the current request is handled
    (threads it hands work to included: they run in a copy of its context, which shares the list)."""
    rows: list[int] = []
    _rows_this_request.set(rows)
    return rows


@event.listens_for(m.AuditEntry, "after_insert")
def _note_row(_mapper: Any, _connection: Any, entry: m.AuditEntry) -> None:
    rows = _rows_this_request.get()
    if rows is not None:
        rows.append(entry.id)


log = logging.getLogger("pamlab.audit")
RETRY_S = 0.5


@dataclass(frozen=True)
class AuditRow:
    actor: str
    action: str
    request: dict[str, Any]
    outcome: str
    detail: str | None
    at: datetime


class AuditLog:
    def __init__(self, sessions: sessionmaker[Session]) -> None:
        self._sessions = sessions
        self._later: queue.Queue[AuditRow | None] = queue.Queue()
        self.last_error: str | None = None  # the writer's last failure, until a row is stored
        self._thread = threading.Thread(target=self._run, name="pamlab-audit", daemon=True)
        self._thread.start()

    def now(self, actor: str, action: str, request: dict[str, Any], outcome: str, detail: str | None) -> None:
        """Stored before this returns, or, while the database refuses it, queued to be stored when it is back."""
        row = AuditRow(actor, action, request, outcome, detail, datetime.now(UTC))
        try:
            self._store(row)
        except DBAPIError:
            log.warning("audit row of %s by %s queued: the database refused it", action, actor)
            self._later.put(row)

    def later(self, actor: str, action: str, request: dict[str, Any], outcome: str, detail: str | None) -> None:
        self._later.put(AuditRow(actor, action, request, outcome, detail, datetime.now(UTC)))

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    @property
    def backlog(self) -> int:
        return self._later.qsize()

    def _store(self, row: AuditRow) -> None:
        record(self._sessions, row.actor, row.action, row.request, row.outcome, row.detail, at=row.at)

    def _run(self) -> None:
        while True:
            row = self._later.get()
            if row is None:
                return
            while True:
                try:
                    self._store(row)
                    self.last_error = None
                    break
                except Exception as exc:
                    if self.last_error is None:
                        log.exception("audit row not stored yet; retrying every %.1f s", RETRY_S)
                    self.last_error = f"{type(exc).__name__}: {exc}"[:300]
                    time.sleep(RETRY_S)

    def stop(self) -> None:
        self._later.put(None)
        self._thread.join(10.0)
