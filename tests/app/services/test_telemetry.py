"""The telemetry pump: what it passes on, and the newest row a status read sees."""

from __future__ import annotations

import numpy as np

from app.control.shared.ring import FIELDS, INDEX, TelemetryRing
from app.control.shared.safety import State
from app.services.telemetry import TelemetryPump


def _row(tick: int, state: State) -> np.ndarray:
    row = np.zeros(len(FIELDS))
    row[INDEX["tick"]] = tick
    row[INDEX["state"]] = int(state)
    return row


def test_the_newest_row_is_the_loops_even_before_the_pump_has_passed_it_on() -> None:
    ring = TelemetryRing(slots=64, create=True)
    reader = TelemetryRing(ring.name)
    pump = TelemetryPump(reader, 1000.0)  # its thread never started: the test pumps by hand
    seen: list[np.ndarray] = []
    pump.add_sink(seen.append)
    try:
        assert pump.newest() is None and pump.latest is None
        ring.write(_row(1, State.RUNNING))
        pump.pump_once()
        # a web process stalled here: the loop latched HOLD while nothing in it ran
        for tick in range(2, 40):
            ring.write(_row(tick, State.HOLD))
        assert pump.latest is not None and State(int(pump.latest[INDEX["state"]])) is State.RUNNING
        newest = pump.newest()
        assert newest is not None and newest[INDEX["tick"]] == 39 and State(int(newest[INDEX["state"]])) is State.HOLD
        # reading the newest row takes nothing from the pump: every row still goes to the sinks, in order
        pump.pump_once()
        ticks = np.concatenate([rows[:, INDEX["tick"]] for rows in seen])
        assert ticks.tolist() == list(range(1, 40))
    finally:
        reader.close()
        ring.close(unlink=True)
