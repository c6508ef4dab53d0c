"""What /api/health reports: each part the service needs to be safe and to record, alive or not."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy import text
from sqlalchemy.orm import Session, sessionmaker

from app.control.web.client import ControlClient
from app.services.audit import AuditLog
from app.services.hub import TelemetryHub
from app.services.recorder import Recorder
from app.services.telemetry import TelemetryPump

PROBE_EVERY_S = 1.0


@dataclass
class DatabaseProbe:
    """Whether the database answers a query, asked at most once a second (a health poll at 50 Hz must not
    become 50 queries a second)."""

    sessions: sessionmaker[Session]
    _checked_at: float = -1e9
    _error: str | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def error(self) -> str | None:
        with self._lock:
            now = time.monotonic()
            if now - self._checked_at >= PROBE_EVERY_S:
                self._checked_at = now
                try:
                    with self.sessions() as session:
                        session.execute(text("SELECT 1"))
                    self._error = None
                except Exception as exc:
                    self._error = f"{type(exc).__name__}: {exc}"[:300]
            return self._error


@dataclass
class Health:
    client: ControlClient
    pump: TelemetryPump
    recorder: Recorder
    audit: AuditLog
    hub: TelemetryHub
    database: DatabaseProbe

    def report(self) -> dict[str, Any]:
        threads = self.client.threads()
        parts: dict[str, dict[str, Any]] = {
            "control_process": {
                "ok": self.client.alive,
                "reason": self.client.down_reason,
                "restarts": self.client.restarts,
            },
            "ack_reader": {"ok": threads["ack_reader"].alive, "listener_failures": self.client.listener_failures},
            "control_watch": {"ok": threads["control_watch"].alive},
            "telemetry_pump": {"ok": self.pump.alive, "sink_failures": self.pump.sink_failures},
            "recorder": {"ok": self.recorder.alive, "failures": self.recorder.failures},
            "audit": {"ok": self.audit.alive, "backlog": self.audit.backlog},
            "database": self._database(),
        }
        ok = all(part["ok"] for part in parts.values())
        return {
            "ok": ok,
            "control_alive": self.client.alive,
            "parts": parts,
            "websocket": {"clients": self.hub.count, "slow_clients_closed": self.hub.slow_clients_closed},
        }

    def _database(self) -> dict[str, Any]:
        """Down while it does not answer, or while it refuses the recorder's or the audit's writes (a full
        disk still answers reads)."""
        error = self.database.error() or self.recorder.last_error or self.audit.last_error
        return {"ok": error is None, "reason": error, "recorder_backlog": self.recorder.backlog}
