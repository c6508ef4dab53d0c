"""The service's log: one JSON object a line (time in UTC, level, process, logger, message, and the
exception's text where there is one), so a log collector (Loki, journald, Elastic) can filter state
changes, faults and command outcomes by field."""

from __future__ import annotations

import json
import logging
from datetime import UTC, datetime


class JsonLines(logging.Formatter):
    def __init__(self, process: str) -> None:
        super().__init__()
        self.process = process

    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "time": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="microseconds"),
            "level": record.levelname,
            "process": self.process,
            "logger": record.name,
            "message": record.getMessage(),
        }
        if record.exc_info:
            entry["exception"] = self.formatException(record.exc_info)
        return json.dumps(entry, ensure_ascii=False)


def log_to_stderr(process: str) -> None:
    """pamlab's own loggers at INFO and up; the libraries' stay at their own defaults."""
    handler = logging.StreamHandler()
    handler.setFormatter(JsonLines(process))
    ours = logging.getLogger("pamlab")
    ours.setLevel(logging.INFO)
    ours.addHandler(handler)
    ours.propagate = False
