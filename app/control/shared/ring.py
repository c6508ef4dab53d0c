"""Telemetry ring in shared memory: one writer (the control loop) that never blocks, readers that poll.

Layout: a float64 header [samples written so far], then SLOTS rows of FIELDS. The writer fills a row,
then publishes the new count; a reader copies rows it has not seen and, after copying, re-reads the
count to discard any row the writer may have lapped meanwhile.
"""

from __future__ import annotations

from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory

import numpy as np

FIELDS = (
    "tick",
    "t",  # control clock [s] since the loop started
    "wall",  # time.time() at the tick, for latency from sample to client
    "state",
    "run_id",  # 0: no run
    "seq",  # last applied command sequence number
    "theta_d",
    "omega_d",
    "theta",  # measured
    "pressure",  # measured, gauge Pa
    "pressure_d",
    "u",
    "u_ff",
    "u_fb",
    "p_term",
    "i_term",
    "d_term",
    "payload_kg",  # the payload on the arm as the rig says (simulated, emulated, a load cell), else the model's
    "payload_model_kg",  # the payload the controller's model is told: typed, or the estimate when fed
    "payload_estimate_kg",  # online estimate from angle and pressure (NaN until it has one)
    "payload_estimate_sigma_kg",
    "payload_estimate_confidence",  # 0..1
    "period_error",  # actual minus nominal period [s]
    "exec_time",  # tick computation [s]
    "overrun",
)
INDEX = {name: i for i, name in enumerate(FIELDS)}
HEADER = 8


def _open(name: str | None, create: bool, size: int) -> shared_memory.SharedMemory:
    shm = shared_memory.SharedMemory(name=name, create=create, size=size if create else 0)
    # Python 3.11 registers every segment with the resource tracker, which unlinks it when the process
    # that opened it dies: a killed web process would take the ring from the control process that
    # still holds the arm. The control process unlinks both segments itself when it exits.
    resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    return shm


def _release(shm: shared_memory.SharedMemory, unlink: bool) -> None:
    shm.close()
    if unlink:
        resource_tracker.register(shm._name, "shared_memory")  # type: ignore[attr-defined]
        shm.unlink()  # unlink() unregisters it again


@dataclass(frozen=True)
class Batch:
    rows: np.ndarray  # (n, len(FIELDS))
    dropped: int  # rows the reader lost to the writer lapping it

    def column(self, name: str) -> np.ndarray:
        return self.rows[:, INDEX[name]]


class TelemetryRing:
    def __init__(self, name: str | None = None, slots: int = 16384, create: bool = False) -> None:
        size = (HEADER + slots * len(FIELDS)) * 8
        self._shm = _open(name, create, size)
        self.slots = slots if create else (self._shm.size // 8 - HEADER) // len(FIELDS)
        self._header = np.ndarray((HEADER,), dtype=np.float64, buffer=self._shm.buf)
        self._rows = np.ndarray((self.slots, len(FIELDS)), dtype=np.float64, buffer=self._shm.buf, offset=HEADER * 8)
        if create:
            self._header[:] = 0.0
        self._written = int(self._header[0])
        self._read = self._written

    @property
    def name(self) -> str:
        return self._shm.name

    def write(self, row: np.ndarray) -> None:
        self._rows[self._written % self.slots] = row
        self._written += 1
        self._header[0] = self._written

    def read_new(self) -> Batch:
        end = int(self._header[0])
        start = self._read
        dropped = 0
        if end - start > self.slots:
            dropped = end - start - self.slots
            start = end - self.slots
        idx = np.arange(start, end) % self.slots
        rows = self._rows[idx].copy()
        lapped = int(self._header[0]) - self.slots  # rows below this index may have been overwritten
        if lapped > start:
            cut = lapped - start
            rows = rows[cut:]
            dropped += cut
        self._read = end
        return Batch(rows, dropped)

    def history(self) -> np.ndarray:
        """Every row the ring still holds, oldest first (for a reader that attaches late)."""
        end = int(self._header[0])
        start = max(0, end - self.slots)
        rows = self._rows[np.arange(start, end) % self.slots].copy()
        lapped = int(self._header[0]) - self.slots
        return rows[max(0, lapped - start) :]

    def latest(self) -> np.ndarray | None:
        end = int(self._header[0])
        return None if end == 0 else self._rows[(end - 1) % self.slots].copy()

    def close(self, unlink: bool = False) -> None:
        # numpy views must go before the buffer can be released
        del self._header, self._rows
        _release(self._shm, unlink)


class Heartbeat:
    """A monotonic timestamp in shared memory: the web process beats, the control loop checks its age."""

    def __init__(self, name: str | None = None, create: bool = False) -> None:
        self._shm = _open(name, create, 8)
        self._value = np.ndarray((1,), dtype=np.float64, buffer=self._shm.buf)

    @property
    def name(self) -> str:
        return self._shm.name

    def beat(self, now: float) -> None:
        self._value[0] = now

    def last(self) -> float:
        return float(self._value[0])

    def close(self, unlink: bool = False) -> None:
        del self._value
        _release(self._shm, unlink)
