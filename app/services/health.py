"""What /api/health reports: each part the service needs to be safe and to record, alive or not."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from app.control.client import ControlClient
from app.services.audit import AuditLog
from app.services.hub import TelemetryHub
from app.services.recorder import Recorder
from app.services.telemetry import TelemetryPump


@dataclass
class Health:
    client: ControlClient
    pump: TelemetryPump
    recorder: Recorder
    audit: AuditLog
    hub: TelemetryHub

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
        }
        ok = all(part["ok"] for part in parts.values())
        return {
            "ok": ok,
            "control_alive": self.client.alive,
            "parts": parts,
            "websocket": {"clients": self.hub.count, "slow_clients_closed": self.hub.slow_clients_closed},
        }
