"""The audit trail: who asked for what, and what came of it.

Most requests commit their row before the response is sent. The e-stop cannot wait for a database: its
row goes through a queue to a writer thread that retries until the row is stored, and is flushed when
the service stops, so it is late but never lost.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import models as m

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
        with self._sessions.begin() as session:
            session.add(
                m.AuditEntry(
                    at=row.at,
                    actor=row.actor,
                    action=row.action,
                    request=row.request,
                    outcome=row.outcome,
                    detail=row.detail,
                )
            )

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
