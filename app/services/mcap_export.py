"""A run as an MCAP file (https://mcap.dev): one JSON-schema channel per signal group and one for the events,
so Foxglove and PlotJuggler open it as it is.

Every recorded 1-kHz sample is one message on each signal channel, stamped with the sample's wall clock
(log and publish time, ns since the Unix epoch); each message also carries the run's own clock (`t_s`, seconds
from the run's start) and the control tick, so plots can be read against the run as well as against the clock.
Non-finite values (a reference outside a run, a sensor not read) are written as null.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from app.control.shared.safety import State

PROFILE = ""  # no ROS profile: plain JSON messages
LIBRARY = "pamlab"
MESSAGES_PER_PIECE = 2000  # rows between two pieces handed to the response stream

# topic -> (schema name, the export's columns it carries, each with its unit in its name)
SIGNAL_GROUPS: dict[str, tuple[str, tuple[str, ...]]] = {
    "/pamlab/angle": ("pamlab.Angle", ("angle_deg", "angle_desired_deg", "rate_desired_deg_s")),
    "/pamlab/pressure": ("pamlab.Pressure", ("pressure_kpa", "pressure_desired_kpa")),
    "/pamlab/valve": (
        "pamlab.Valve",
        ("u_v", "u_feedforward_v", "u_feedback_v", "p_term_v", "i_term_v", "d_term_v"),
    ),
    "/pamlab/payload": (
        "pamlab.Payload",
        (
            "payload_kg",
            "payload_model_kg",
            "payload_estimate_kg",
            "payload_estimate_sigma_kg",
            "payload_estimate_confidence",
        ),
    ),
    "/pamlab/loop": ("pamlab.Loop", ("state", "state_name", "seq", "period_error_ms", "exec_time_ms")),
}
# the state's name beside its number (a bare 2 means nothing in a plot's legend), derived from `state`
STATE_NAME = "state_name"
EVENTS_TOPIC = "/pamlab/events"
CLOCK_FIELDS = ("t_s", "tick")  # in every signal message
INTEGER_FIELDS = frozenset(("tick", "state", "seq"))


class _Sink:
    """A file-like the MCAP writer writes to; what it holds is taken piece by piece for the response."""

    def __init__(self) -> None:
        self._buffer = bytearray()
        self._written = 0

    def write(self, data: bytes) -> int:
        self._buffer += data
        self._written += len(data)
        return len(data)

    def tell(self) -> int:
        return self._written

    def flush(self) -> None:
        pass

    def take(self) -> bytes:
        out, self._buffer = bytes(self._buffer), bytearray()
        return out


def signal_schema(name: str, fields: tuple[str, ...]) -> dict[str, Any]:
    properties: dict[str, Any] = {
        "t_s": {"type": "number", "description": "seconds from the start of the run"},
        "tick": {"type": "integer", "description": "control-loop tick"},
    }
    for field in fields:
        if field == STATE_NAME:
            properties[field] = {"type": "string", "enum": [s.name for s in State]}
        else:
            properties[field] = {"type": ["integer"] if field in INTEGER_FIELDS else ["number", "null"]}
    return {"title": name, "type": "object", "properties": properties, "required": list(properties)}


EVENT_SCHEMA: dict[str, Any] = {
    "title": "pamlab.Event",
    "type": "object",
    "properties": {
        "kind": {"type": "string"},
        "actor": {"type": "string"},
        "tick": {"type": ["integer", "null"]},
        "t_s": {"type": ["number", "null"], "description": "seconds from the start of the run"},
        "data": {"type": "object"},
    },
    "required": ["kind", "actor", "tick", "t_s", "data"],
}


def state_name(v: float) -> str:
    """A recorded state number as its name (State); a number no state has stays a number, as text."""
    try:
        return State(int(v)).name
    except ValueError:
        return str(int(v))


def _value(field: str, v: float) -> float | int | str | None:
    if field == STATE_NAME:
        return state_name(v)
    if not math.isfinite(v):
        return None
    return int(v) if field in INTEGER_FIELDS else float(v)


def _ns(wall_s: float) -> int:
    return max(0, round(wall_s * 1e9))


def _event_wall_s(event: dict[str, Any], rows: np.ndarray, col: dict[str, int], dt: float) -> float:
    """An event on the samples' clock: its tick against the first sample's (the database's `at` is only the
    time the row was written, and SQLite keeps no time zone), else `at` read as UTC."""
    tick = event.get("tick")
    if tick is not None and len(rows):
        first = rows[0]
        return float(first[col["wall_s"]]) + (tick - float(first[col["tick"]])) * dt
    at = event["at"]
    if isinstance(at, datetime):
        return (at if at.tzinfo is not None else at.replace(tzinfo=UTC)).timestamp()
    return float(at)


def mcap_pieces(
    run: dict[str, Any], names: list[str], rows: np.ndarray, events: list[dict[str, Any]], dt: float
) -> Iterator[bytes]:
    """The run's samples (columns `names`, as RunService.telemetry gives them) and events as MCAP bytes."""
    sink = _Sink()
    writer = Writer(sink, compression=CompressionType.LZ4)  # type: ignore[arg-type]
    writer.start(profile=PROFILE, library=LIBRARY)
    col = {name: i for i, name in enumerate(names)}
    channels: list[tuple[int, list[tuple[str, int]]]] = []
    metadata = {"run_id": str(run["id"]), "controller": str(run["controller"]), "payload_kg": str(run["payload_kg"])}
    for topic, (schema_name, fields) in SIGNAL_GROUPS.items():
        schema_id = writer.register_schema(
            schema_name, "jsonschema", json.dumps(signal_schema(schema_name, fields)).encode()
        )
        channel_id = writer.register_channel(topic, "json", schema_id, metadata)
        source = {STATE_NAME: "state"}
        channels.append((channel_id, [(f, col[source.get(f, f)]) for f in (*CLOCK_FIELDS, *fields)]))
    event_schema = writer.register_schema("pamlab.Event", "jsonschema", json.dumps(EVENT_SCHEMA).encode())
    events_channel = writer.register_channel(EVENTS_TOPIC, "json", event_schema, metadata)
    writer.add_metadata("pamlab.run", {k: json.dumps(run.get(k), default=str) for k in ("id", "controller", "gains")})
    yield sink.take()

    wall = col["wall_s"]
    for start in range(0, len(rows), MESSAGES_PER_PIECE):
        for row in rows[start : start + MESSAGES_PER_PIECE]:
            stamp = _ns(float(row[wall]))
            sequence = int(row[col["tick"]])
            for channel_id, columns in channels:
                message = {f: _value(f, float(row[i])) for f, i in columns}
                writer.add_message(channel_id, stamp, json.dumps(message).encode(), stamp, sequence)
        yield sink.take()

    for sequence, event in enumerate(events):
        stamp = _ns(_event_wall_s(event, rows, col, dt))
        message = {k: event[k] for k in ("kind", "actor", "tick", "t_s", "data")}
        writer.add_message(events_channel, stamp, json.dumps(message, default=str).encode(), stamp, sequence)
    writer.finish()
    yield sink.take()
