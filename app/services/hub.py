"""WebSocket fan-out: each client gets the telemetry decimated to its own rate through a bounded queue.

The pump thread only hands rows over; a client that reads slowly has its oldest messages dropped, so
it never delays the other clients, the recorder or the loop.
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.control.shared.safety import State
from app.json_safe import json_safe
from app.schemas.telemetry import UNITS

QUEUE_MESSAGES = 64
SLOW_CLIENT_S = 3.0  # a client whose backlog stays full this long is closed
STATE_NAMES = {int(s): s.name for s in State}


def sample_json(row: np.ndarray) -> dict[str, Any]:
    out: dict[str, Any] = {
        "t": float(row[INDEX["t"]]),
        "wall": float(row[INDEX["wall"]]),
        "tick": int(row[INDEX["tick"]]),
        "run_id": int(row[INDEX["run_id"]]),
        "seq": int(row[INDEX["seq"]]),
        "state": STATE_NAMES.get(int(row[INDEX["state"]]), "UNKNOWN"),
    }
    for source, name, scale in UNITS:
        value = float(row[INDEX[source]])
        out[name] = value * scale if math.isfinite(value) else None
    desired, measured = out["angle_desired_deg"], out["angle_deg"]
    out["error_deg"] = desired - measured if desired is not None and measured is not None else None
    return out


@dataclass(eq=False)
class Subscriber:
    rate_hz: float
    queue: asyncio.Queue[str] = field(default_factory=lambda: asyncio.Queue(QUEUE_MESSAGES))
    next_t: float = -math.inf
    dropped: int = 0
    sent: int = 0
    full_since: float | None = None
    too_slow: asyncio.Event = field(default_factory=asyncio.Event)


class TelemetryHub:
    def __init__(self, loop: asyncio.AbstractEventLoop, health: Any) -> None:
        self._loop = loop
        self._subscribers: set[Subscriber] = set()
        self._health = health
        self._next_health = 0.0
        self.slow_clients_closed = 0

    def subscribe(self, rate_hz: float) -> Subscriber:
        sub = Subscriber(rate_hz)
        self._subscribers.add(sub)
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self._subscribers.discard(sub)

    @property
    def count(self) -> int:
        return len(self._subscribers)

    def queues(self) -> list[tuple[int, int]]:
        """Each client's backlog now and the messages it has had dropped, for GET /metrics."""
        return [(sub.queue.qsize(), sub.dropped) for sub in list(self._subscribers)]

    # pump thread
    def on_rows(self, rows: np.ndarray) -> None:
        if not self._subscribers:
            return
        t = rows[:, INDEX["t"]]
        for sub in list(self._subscribers):
            picked = []
            for i in range(len(rows)):
                if t[i] >= sub.next_t:
                    picked.append(sample_json(rows[i]))
                    sub.next_t = max(sub.next_t + 1.0 / sub.rate_hz, t[i])
            if picked:
                self._post(sub, json.dumps({"type": "telemetry", "samples": picked}))
        if t[-1] >= self._next_health:
            self._next_health = t[-1] + 1.0
            self.broadcast({"type": "health", "loop": self._health()})

    # ack thread
    def on_message(self, message: c.Ack | c.Event) -> None:
        if isinstance(message, c.Ack):
            self.broadcast(
                {
                    "type": "ack",
                    "ok": message.ok,
                    "seq": message.seq,
                    "tick": message.tick,
                    "error": message.error,
                    "applied": message.applied,
                }
            )
        elif message.kind == c.EventKind.DRIVER_INFO:  # the link's live figures, once a second: not an event of a run
            self.broadcast({"type": "driver", "info": message.data})
        else:
            self.broadcast(
                {
                    "type": "event",
                    "kind": message.kind,
                    "tick": message.tick,
                    "actor": message.actor,
                    "run_id": message.run_id,
                    "data": message.data,
                    "wall": message.wall,
                }
            )

    def broadcast(self, payload: dict[str, Any]) -> None:
        text = json.dumps(json_safe(payload), default=str, allow_nan=False)
        for sub in list(self._subscribers):
            self._post(sub, text)

    def _post(self, sub: Subscriber, text: str) -> None:
        self._loop.call_soon_threadsafe(self._deliver, sub, text)

    def _deliver(self, sub: Subscriber, text: str) -> None:
        if sub.queue.full():
            sub.queue.get_nowait()
            sub.dropped += 1
            now = time.monotonic()
            if sub.full_since is None:
                sub.full_since = now
            elif now - sub.full_since > SLOW_CLIENT_S and not sub.too_slow.is_set():
                self.slow_clients_closed += 1
                sub.too_slow.set()
        else:
            sub.full_since = None
        sub.queue.put_nowait(text)
