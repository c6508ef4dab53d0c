"""The audit log: who asked for what change, and how it ended; each row committed before the answer is sent."""

from __future__ import annotations

from contextvars import ContextVar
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
) -> None:
    with sessions.begin() as session:
        session.add(m.AuditEntry(actor=actor[:64], action=action[:64], request=request, outcome=outcome, detail=detail))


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
