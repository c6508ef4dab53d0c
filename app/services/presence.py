"""Operator presence: a run started from the panel holds when the panel's WebSocket has been gone for
longer than the presence timeout (2 s by default).

Each WebSocket gets a session id in its hello; a run that names it in `presence_session` is watched.
The watch lives in the web process's event loop: if that loop is wedged, the control process's
heartbeat check holds the arm instead.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger("pamlab.presence")
CHECK_PERIOD_S = 0.1
UNSEEN_GRACE_S = 10.0  # a watched run that never shows as current is given up after this


@dataclass
class _Watched:
    run_id: int
    session_id: str
    since: float
    seen_running: bool = False


class PresenceWatch:
    def __init__(
        self,
        timeout_s: float,
        current_run: Callable[[], int | None],
        hold: Callable[[str], object],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.timeout_s = timeout_s
        self._current_run = current_run
        self._hold = hold
        self._clock = clock
        self._connected: dict[str, int] = {}  # session id -> open connections
        self._gone_since: dict[str, float] = {}
        self._watched: _Watched | None = None
        self.trips = 0

    def connect(self, session_id: str) -> None:
        self._connected[session_id] = self._connected.get(session_id, 0) + 1
        self._gone_since.pop(session_id, None)

    def disconnect(self, session_id: str) -> None:
        left = self._connected.get(session_id, 0) - 1
        if left > 0:
            self._connected[session_id] = left
            return
        self._connected.pop(session_id, None)
        self._gone_since[session_id] = self._clock()
        if len(self._gone_since) > 1000:  # bounded: forget the oldest departures
            for key in sorted(self._gone_since, key=self._gone_since.__getitem__)[:500]:
                del self._gone_since[key]

    def watch(self, run_id: int, session_id: str) -> None:
        self._watched = _Watched(run_id, session_id, self._clock())

    def due(self) -> str | None:
        """The reason to hold now, if any (and the watch ends with it)."""
        watched = self._watched
        if watched is None:
            return None
        now = self._clock()
        current = self._current_run()
        if current == watched.run_id:
            watched.seen_running = True
        elif watched.seen_running or now - watched.since > UNSEEN_GRACE_S:
            self._watched = None  # that run is over
            return None
        else:
            return None
        if watched.session_id in self._connected:
            return None
        gone = now - self._gone_since.get(watched.session_id, watched.since)
        if gone <= self.timeout_s:
            return None
        self._watched = None
        self.trips += 1
        return f"operator presence lost: the panel's connection has been gone for {gone:.1f} s"

    async def run(self) -> None:
        while True:
            await asyncio.sleep(CHECK_PERIOD_S)
            reason = self.due()
            if reason is None:
                continue
            log.warning("%s", reason)
            try:
                await asyncio.to_thread(self._hold, reason)
            except Exception:
                log.exception("presence hold failed")
