"""The service log: one JSON object a line, with the fields a log collector filters on."""

from __future__ import annotations

import json
import logging

from app.logs import JsonLines


def test_a_state_change_and_a_fault_are_json_lines_with_their_fields():
    formatter = JsonLines("control")
    record = logging.LogRecord(
        "pamlab.control", logging.WARNING, __file__, 1, "state %s -> %s", ("RUNNING", "HOLD"), None
    )
    entry = json.loads(formatter.format(record))
    assert entry["level"] == "WARNING" and entry["process"] == "control" and entry["logger"] == "pamlab.control"
    assert entry["message"] == "state RUNNING -> HOLD" and entry["time"].endswith("+00:00")
    try:
        raise ZeroDivisionError("gain schedule divided by zero")
    except ZeroDivisionError:
        import sys

        failed = logging.LogRecord("pamlab.control", logging.ERROR, __file__, 1, "tick failed", (), sys.exc_info())
    entry = json.loads(formatter.format(failed))
    assert "ZeroDivisionError: gain schedule divided by zero" in entry["exception"]
    assert "\n" not in formatter.format(failed)  # one line per entry, the traceback escaped inside it
