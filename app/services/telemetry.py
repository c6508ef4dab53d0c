"""The telemetry pump: reads the ring every few milliseconds and feeds the sinks; keeps loop health."""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np

from app.control.shared.ring import INDEX, Batch, TelemetryRing

PUMP_PERIOD_S = 0.005
log = logging.getLogger("pamlab.telemetry")
HEALTH_WINDOW_TICKS = 5000


class TelemetryPump:
    def __init__(self, ring: TelemetryRing, rate_hz: float) -> None:
        self._ring = ring
        self._rate_hz = rate_hz
        self._sinks: list[Callable[[np.ndarray], None]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pamlab-telemetry", daemon=True)
        self._window: deque[np.ndarray] = deque()
        self._window_rows = 0
        self.latest: np.ndarray | None = None
        self._seen = threading.Condition()
        self.dropped = 0
        self.total = 0
        self.sink_failures = 0
        self._ring_lock = threading.Lock()
        self._swap_lock = threading.Lock()  # held only to swap or read the ring's newest row: never for long

    def add_sink(self, sink: Callable[[np.ndarray], None]) -> None:
        self._sinks.append(sink)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.pump_once()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def switch_ring(self, ring: TelemetryRing) -> None:
        """Read what the old ring still holds, then follow the new one (a restarted control process)."""
        with self._ring_lock:
            self._pump_locked()
            with self._swap_lock:
                old, self._ring = self._ring, ring
                old.close()

    def newest(self) -> np.ndarray | None:
        """The control process's newest row, read from the ring now: a status read right after the web
        process was stalled shows the loop's state, not the last row the pump had passed on before."""
        with self._swap_lock:
            row = self._ring.latest()
        return row if row is not None else self.latest

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.pump_once()
            except Exception:  # the pump feeds the recorder: it must outlive any one bad batch
                log.exception("telemetry pump failed")
            time.sleep(PUMP_PERIOD_S)

    def pump_once(self) -> Batch:
        with self._ring_lock:
            return self._pump_locked()

    def _pump_locked(self) -> Batch:
        batch = self._ring.read_new()
        self.dropped += batch.dropped
        if batch.rows.size:
            self.total += len(batch.rows)
            with self._seen:
                self.latest = batch.rows[-1]
                self._seen.notify_all()
            self._window.append(batch.rows[:, [INDEX["period_error"], INDEX["exec_time"], INDEX["overrun"]]])
            self._window_rows += len(batch.rows)
            while self._window_rows - len(self._window[0]) >= HEALTH_WINDOW_TICKS:
                self._window_rows -= len(self._window.popleft())
            for sink in self._sinks:
                try:
                    sink(batch.rows)
                except Exception:  # a failing sink is logged; the others still get the rows
                    self.sink_failures += 1
                    log.exception("telemetry sink %r failed", sink)
        return batch

    def wait_for_tick(self, tick: int, timeout_s: float = 0.1) -> bool:
        """Block until a row of this tick (or later) has been read, so a status follows its command."""
        with self._seen:
            return self._seen.wait_for(
                lambda: self.latest is not None and self.latest[INDEX["tick"]] >= tick, timeout_s
            )

    def health(self) -> dict[str, Any]:
        """Loop health over the last HEALTH_WINDOW_TICKS ticks, in ms."""
        if not self._window:
            return {"window_ticks": 0}
        data = np.concatenate(list(self._window))
        period = np.abs(data[:, 0]) * 1e3
        execution = data[:, 1] * 1e3
        return {
            "window_ticks": int(len(data)),
            "rate_hz": self._rate_hz,
            "period_error_ms": {
                "p50": float(np.percentile(period, 50)),
                "p99": float(np.percentile(period, 99)),
                "max": float(period.max()),
            },
            "exec_time_ms": {
                "p50": float(np.percentile(execution, 50)),
                "p99": float(np.percentile(execution, 99)),
                "max": float(execution.max()),
            },
            "overruns": int(data[:, 2].sum()),
            "dropped_by_reader": self.dropped,
        }
