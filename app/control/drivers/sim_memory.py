"""The simulated arm's state outside the control process, so that it outlives it as a real arm would.

A real arm stays where it was held when its controller crashes or is restarted. The simulated one does
too: its state (pamcore.rig.STATE_FIELDS) is written, every tick, into a small POSIX shared-memory segment
named after the simulated rig (`PAMLAB_SIM_RIG`, by default one per database), and a control process that
opens the same rig starts from it. The segment is removed when the service stops cleanly
(`forget_arm`); after a crash it stays, so the restart paths can be exercised on the simulator.

Layout: float64 [MAGIC, generation, state...]; the magic is written last on creation and the generation
counts writes, so a half-written segment (a process killed while creating it) is not taken for an arm.
"""

from __future__ import annotations

import contextlib
import hashlib
import re
from multiprocessing import resource_tracker, shared_memory

import numpy as np

from pamcore.rig import STATE_SIZE

MAGIC = 7.25e12  # "an arm lives here"
_HEADER = 2


def segment_name(rig: str) -> str:
    safe = re.sub(r"[^A-Za-z0-9_]", "_", rig)[:24]
    return f"pamlab-simarm-{safe}-{hashlib.sha256(rig.encode()).hexdigest()[:10]}"


def rig_for_database(database_url: str) -> str:
    """The default simulated rig: one per database, so two services on two databases have two arms."""
    return "db-" + hashlib.sha256(database_url.encode()).hexdigest()[:16]


class ArmMemory:
    """This process's view of one simulated arm's stored state."""

    def __init__(self, rig: str) -> None:
        self.name = segment_name(rig)
        size = (_HEADER + STATE_SIZE) * 8
        try:
            self._shm = shared_memory.SharedMemory(self.name, create=True, size=size)
            created = True
        except FileExistsError:
            self._shm = shared_memory.SharedMemory(self.name)
            created = False
        # the segment must outlive this process: keep multiprocessing's tracker from unlinking it at exit
        with contextlib.suppress(Exception):
            resource_tracker.unregister(self._shm._name, "shared_memory")  # type: ignore[attr-defined]
        self._values = np.ndarray((_HEADER + STATE_SIZE,), dtype=np.float64, buffer=self._shm.buf)
        if created:
            self._values[:] = 0.0

    def stored(self) -> np.ndarray | None:
        """The arm's last stored state, or None when no arm has been stored here yet."""
        if self._values[0] != MAGIC or not np.all(np.isfinite(self._values[_HEADER:])):
            return None
        return self._values[_HEADER:].copy()

    @property
    def state(self) -> np.ndarray:
        """The state slots, to be written in place (pamcore.rig.SimulatedRig.store)."""
        return self._values[_HEADER:]

    def written(self) -> None:
        self._values[1] += 1.0
        self._values[0] = MAGIC

    def close(self) -> None:
        self._values = np.zeros(0)
        with contextlib.suppress(Exception):
            self._shm.close()


def forget_arm(rig: str) -> None:
    """Remove a simulated arm's stored state: the next control process finds the arm at rest."""
    with contextlib.suppress(FileNotFoundError):
        segment = shared_memory.SharedMemory(segment_name(rig))  # registered with the tracker ...
        segment.close()
        segment.unlink()  # ... and unregistered
