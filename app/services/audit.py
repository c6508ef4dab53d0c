"""The audit log: who asked for what change, and how it ended.

Each row is committed before the answer is sent, with one exception: the e-stop cannot wait for a database,
so its row goes through a queue to a writer thread that retries until the row is stored, and is flushed
when the service stops: late, but never lost.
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


def audit_log(sessions: sessionmaker[Session], limit: int, offset: int) -> list[dict[str, Any]]:
    """The newest entries first."""
    with sessions() as session:
        rows = session.scalars(select(m.AuditEntry).order_by(m.AuditEntry.id.desc()).limit(limit).offset(offset))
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
        self._thread = threading.Thread(target=self._run, name="pamlab-audit", daemon=True)
        self._thread.start()

    def now(self, actor: str, action: str, request: dict[str, Any], outcome: str, detail: str | None) -> None:
        self._store(AuditRow(actor, action, request, outcome, detail, datetime.now(UTC)))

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
                    break
                except Exception:
                    log.exception("audit row not stored yet; retrying")
                    time.sleep(RETRY_S)

    def stop(self) -> None:
        self._later.put(None)
        self._thread.join(10.0)
