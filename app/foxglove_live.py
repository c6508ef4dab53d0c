"""Foxglove live: the live telemetry over the Foxglove WebSocket protocol, served by the foxglove-sdk package
in the web process, with the channels and schemas of the MCAP export (app/services/mcap_export.py), so a
Foxglove layout made on an exported run shows the arm live as it is.

The SDK's server listens on loopback only (PAMLAB_FOXGLOVE_PORT) and checks nobody: clients reach it through
WS /ws/foxglove (app/api/foxglove.py), which signs them in as WS /ws/telemetry does and relays the protocol.
Nothing is published while no signed-in client is connected there.

Publishing runs in the telemetry pump's thread, never on the event loop that serves the e-stop, and costs
what it sends: every EVERY_S-th sample of the control clock, each channel only while a client subscribes.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from typing import Any

import foxglove
import numpy as np

from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.json_safe import json_safe
from app.schemas.telemetry import UNITS
from app.services.mcap_export import (
    CLOCK_FIELDS,
    EVENT_SCHEMA,
    EVENTS_TOPIC,
    SIGNAL_GROUPS,
    _value,  # the export's own conversion (null for non-finite, integers): a live message is the MCAP one
    signal_schema,
)

log = logging.getLogger("pamlab.foxglove")
LOOPBACK = "127.0.0.1"
EVERY_S = 0.01  # 100 Hz live: a plot's worth; the MCAP export has every sample
BACKLOG_MESSAGES = 1024  # per client, in the SDK: the oldest message is dropped when it is full


def _schema(name: str, document: dict[str, Any]) -> foxglove.Schema:
    return foxglove.Schema(name=name, encoding="jsonschema", data=json.dumps(document).encode())


def _ns(wall_s: float) -> int:
    return max(0, round(wall_s * 1e9))


class FoxgloveLive:
    def __init__(self, port: int, dt: float) -> None:
        self._wanted_port = port
        self._dt = dt
        self._every = max(1, round(EVERY_S / dt))
        self._server: Any = None
        self._context: foxglove.Context | None = None
        self._signals: list[tuple[foxglove.Channel, tuple[str, ...]]] = []
        self._events: foxglove.Channel | None = None
        self._lock = threading.Lock()
        self._relays = 0
        self._run_start: tuple[int, int] | None = None  # (run id, its start tick)
        self.published = 0  # messages handed to the SDK

    def start(self) -> None:
        # this app's own: several apps in one process (tests) share no channel. Kept: once the context is
        # collected, the server advertises none of its channels
        self._context = context = foxglove.Context()
        for topic, (name, fields) in SIGNAL_GROUPS.items():
            channel = foxglove.Channel(
                topic, schema=_schema(name, signal_schema(name, fields)), message_encoding="json", context=context
            )
            self._signals.append((channel, (*CLOCK_FIELDS, *fields)))
        self._events = foxglove.Channel(
            EVENTS_TOPIC, schema=_schema("pamlab.Event", EVENT_SCHEMA), message_encoding="json", context=context
        )
        # no capability: clients may subscribe, and neither publish, call services nor set parameters
        self._server = foxglove.start_server(
            name="pamlab",
            host=LOOPBACK,
            port=self._wanted_port,
            capabilities=[],
            context=context,
            message_backlog_size=BACKLOG_MESSAGES,
        )
        log.info("Foxglove live on %s:%d (through /ws/foxglove)", LOOPBACK, self._server.port)

    def stop(self) -> None:
        if self._server is not None:
            self._server.stop()
            self._server = None
        for channel, _ in self._signals:
            channel.close()
        if self._events is not None:
            self._events.close()

    @property
    def port(self) -> int:
        if self._server is None:
            raise RuntimeError("Foxglove live is not started")
        return int(self._server.port)

    @property
    def relays(self) -> int:
        """Signed-in clients connected through /ws/foxglove."""
        return self._relays

    def relay_opened(self) -> None:
        with self._lock:
            self._relays += 1

    def relay_closed(self) -> None:
        with self._lock:
            self._relays -= 1

    # pump thread
    def on_rows(self, rows: np.ndarray) -> None:
        if self._server is None or self._relays == 0:
            return
        wanted = [(channel, fields) for channel, fields in self._signals if channel.has_sinks()]
        if not wanted:
            return
        for row in rows[rows[:, INDEX["tick"]] % self._every == 0]:
            values = self._values(row)
            stamp = _ns(float(row[INDEX["wall"]]))
            for channel, fields in wanted:
                message = {f: _value(f, values[f]) for f in fields}
                channel.log(json.dumps(message).encode(), log_time=stamp)
                self.published += 1

    def _values(self, row: np.ndarray) -> dict[str, float]:
        """The export's columns (RunService.telemetry) for one ring row."""
        tick = float(row[INDEX["tick"]])
        values = {
            "t_s": self._t_s(int(row[INDEX["run_id"]]), tick, float(row[INDEX["t"]])),
            "tick": tick,
            "state": float(row[INDEX["state"]]),
            "seq": float(row[INDEX["seq"]]),
        }
        for source, name, scale in UNITS:
            values[name] = float(row[INDEX[source]]) * scale
        return values

    def _t_s(self, run_id: int, tick: float, clock_s: float) -> float:
        """Seconds from the start of the run, as in the export; outside a run (or before its start is known)
        the control clock, seconds since the loop started."""
        start = self._run_start
        if run_id > 0 and start is not None and start[0] == run_id:
            return (tick - start[1]) * self._dt
        return clock_s

    # ack thread
    def on_message(self, message: c.Ack | c.Event) -> None:
        if not isinstance(message, c.Event) or message.kind == "driver_info":
            return  # driver_info: the link's figures once a second, not an event
        if message.kind == "run_started" and message.run_id is not None:
            self._run_start = (message.run_id, message.tick)
        events = self._events
        if events is None or self._server is None or self._relays == 0 or not events.has_sinks():
            return
        start = self._run_start
        in_run = start is not None and message.run_id == start[0]
        t_s = (message.tick - start[1]) * self._dt if in_run and start is not None else None
        body = {"kind": message.kind, "actor": message.actor, "tick": message.tick, "t_s": t_s, "data": message.data}
        stamp = _ns(message.wall) if math.isfinite(message.wall) else None
        events.log(json.dumps(json_safe(body), default=str, allow_nan=False).encode(), log_time=stamp)
        self.published += 1
