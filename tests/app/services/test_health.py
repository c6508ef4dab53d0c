"""/api/health's report: every part, and not ok while any one is down."""

from __future__ import annotations

from pathlib import Path

from app.control.proc.process import LoopConfig
from app.control.web.client import ControlClient
from app.db.engine import make_engine, migrate, session_factory
from app.services.audit import AuditLog
from app.services.health import DatabaseProbe, Health
from app.services.hub import TelemetryHub
from app.services.recorder import Recorder
from app.services.telemetry import TelemetryPump


def test_a_part_that_is_down_makes_the_report_not_ok(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'h.db'}"
    migrate(url)
    sessions = session_factory(make_engine(url))
    client = ControlClient(LoopConfig())  # never started: the control process is down
    pump = TelemetryPump(client.reader(), 1000.0)
    recorder = Recorder(sessions, 1e-3, 0.1)
    audit = AuditLog(sessions)
    hub = TelemetryHub(None, pump.health)  # type: ignore[arg-type]
    health = Health(client, pump, recorder, audit, hub, DatabaseProbe(sessions))
    try:
        report = health.report()
        assert not report["ok"]
        assert {k for k, v in report["parts"].items() if not v["ok"]} == {
            "control_process",
            "ack_reader",
            "control_watch",
            "telemetry_pump",
            "recorder",
        }  # the database answers
        assert report["parts"]["control_process"]["reason"] == "not started"
        pump.start()
        recorder.start()
        down = {k for k, v in health.report()["parts"].items() if not v["ok"]}
        assert down == {"control_process", "ack_reader", "control_watch"}
    finally:
        pump.stop()
        recorder.stop()
        audit.stop()
        client.ring.close(unlink=True)
        client.heartbeat.close(unlink=True)


def test_a_database_that_does_not_answer_is_a_part_down(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'h.db'}"
    migrate(url)
    sessions = session_factory(make_engine(url))
    gone = session_factory(make_engine(f"sqlite:///{tmp_path / 'no-such-dir' / 'h.db'}"))
    client = ControlClient(LoopConfig())
    pump = TelemetryPump(client.reader(), 1000.0)
    recorder = Recorder(sessions, 1e-3, 0.1)
    audit = AuditLog(sessions)
    hub = TelemetryHub(None, pump.health)  # type: ignore[arg-type]
    try:
        answering = Health(client, pump, recorder, audit, hub, DatabaseProbe(sessions)).report()["parts"]["database"]
        assert answering["ok"] and answering["reason"] is None
        silent = Health(client, pump, recorder, audit, hub, DatabaseProbe(gone)).report()
        assert not silent["ok"]
        assert not silent["parts"]["database"]["ok"]
        assert "unable to open database file" in silent["parts"]["database"]["reason"]
        recorder.last_error = "OperationalError: database or disk is full"  # a write refused, reads still answer
        refusing = Health(client, pump, recorder, audit, hub, DatabaseProbe(sessions)).report()["parts"]["database"]
        assert not refusing["ok"] and "disk is full" in refusing["reason"]
    finally:
        audit.stop()
        client.ring.close(unlink=True)
        client.heartbeat.close(unlink=True)
