"""A simulated rig that writes down, in a file, what the control process last did to its valve: for tests
of a control process in another process (where the driver object itself cannot be inspected)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from app.control.drivers import DriverConfig, register
from app.control.drivers.sim import CAPABILITIES, SimulatorDriver


class RecordingDriver(SimulatorDriver):
    name = "recording"

    def __init__(self, config: DriverConfig) -> None:
        super().__init__(dt=config.dt, rest_angle_rad=config.rest_angle_rad, seed=config.seed)
        self._log = Path(config.options["record_path"])
        self.last_command: float | None = None

    def _note(self, line: str) -> None:
        with self._log.open("a") as log:
            log.write(line + "\n")

    def write(self, u: float) -> None:
        self.last_command = u
        super().write(u)

    def write_safe(self) -> None:
        self.last_command = self.safe_output_v
        self._note(f"safe {self.safe_output_v}")
        super().write_safe()

    def close(self) -> None:
        self._note(f"close last={self.last_command}")


register("recording", RecordingDriver, CAPABILITIES)
# the same rig, declared to serve at most 500 Hz: the control process must refuse a faster loop before opening it
register("recording-500", RecordingDriver, dataclasses.replace(CAPABILITIES, max_rate_hz=500.0, default_rate_hz=500.0))


class FineSteppedDriver(RecordingDriver):
    """The same rig for a slow loop (10 Hz: a tick is 100 ms), whose period the plant's integration cannot
    take in one step: it is stepped at 1 ms, as many times a tick as fit."""

    name = "recording-fine"

    def __init__(self, config: DriverConfig) -> None:
        super().__init__(dataclasses.replace(config, dt=1e-3))
        self._substeps = max(1, round(config.dt / 1e-3))

    def write(self, u: float) -> None:
        for _ in range(self._substeps):
            super().write(u)


register("recording-fine", FineSteppedDriver, CAPABILITIES)
