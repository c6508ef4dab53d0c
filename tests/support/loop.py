"""The control loop (app/control/proc/loop.py) ticked from a test: no process, no clock, no sleeps.

`LoopHarness` owns a ControlLoop on a driver the test gives, passes time in (t = ticks x dt), wraps
commands in envelopes, and keeps every telemetry row and every message the loop sends. `SpyDriver` is the
simulator with every valve command kept and read/write faults to order, for the fault-injection tests.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from app.control.drivers import Driver, Sample
from app.control.drivers.sim import SimulatorDriver
from app.control.proc.loop import ControlLoop
from app.control.shared import commands as c
from app.control.shared.safety import Limits, State

DT = 1e-3


class SpyDriver(SimulatorDriver):
    """The simulator, with every command it was given kept, and faults to order."""

    def __init__(self, seed: int = 5) -> None:
        super().__init__(dt=DT, rest_angle_rad=math.radians(10.0), seed=seed)
        self.commands: list[float] = []
        self.safe_writes = 0
        self.read_error: BaseException | None = None
        self.write_error: BaseException | None = None
        self.frozen: Sample | None = None
        self.override: Callable[[Sample, int], Sample] | None = None

    def read(self, deadline_s: float) -> Sample:
        if self.read_error is not None:
            raise self.read_error
        sample = super().read(deadline_s)
        if self.frozen is not None:
            return self.frozen
        if self.override is not None:
            return self.override(sample, len(self.commands))
        return sample

    def write(self, u: float) -> None:
        if self.write_error is not None:
            raise self.write_error
        self.commands.append(u)
        super().write(u)

    def write_safe(self) -> None:
        self.safe_writes += 1
        self.commands.append(self.safe_output_v)
        super().write_safe()


class LoopHarness:
    """A ControlLoop and what it said. `wall_offset_s` puts the samples' wall time that far from the loop's
    clock (a wall clock never starts at zero)."""

    def __init__(
        self,
        driver: Driver | None = None,
        limits: Limits | None = None,
        *,
        dt: float = DT,
        wall_offset_s: float = 0.0,
    ) -> None:
        self.driver: Any = driver if driver is not None else SimulatorDriver(dt=dt, rest_angle_rad=math.radians(10.0))
        self.dt = dt
        self.wall_offset_s = wall_offset_s
        self.messages: list[c.Ack | c.Event] = []
        self.loop = ControlLoop(self.driver, dt, self.messages.append, limits)
        self.rows: list[np.ndarray] = []
        self.ids = 0

    def step(
        self,
        n: int = 1,
        commands: Sequence[c.Command] | None = None,
        *,
        beating: bool = True,
        overran: bool = False,
        web_alive: bool = True,
    ) -> np.ndarray:
        """n ticks, the commands given at the first; the last telemetry row."""
        envelopes = []
        for cmd in commands or ():
            self.ids += 1
            envelopes.append(c.Envelope(self.ids, cmd))
        for _ in range(n):
            t = self.loop.tick_count * self.dt
            row = self.loop.tick(
                t=t,
                wall=self.wall_offset_s + t,
                heartbeat=t if beating else -1.0,
                period_error=0.0,
                exec_time=0.0,
                overran=overran,
                commands=envelopes,
                web_alive=web_alive,
            )
            self.rows.append(row.copy())
            envelopes = []
        return self.rows[-1]

    def send(self, cmd: c.Command) -> c.Ack:
        """One tick with the command; the loop's answer to it."""
        self.step(commands=[cmd])
        return self.ack()

    def acks(self) -> list[c.Ack]:
        return [m for m in self.messages if isinstance(m, c.Ack)]

    def ack(self) -> c.Ack:
        return self.acks()[-1]

    def events(self, kind: str | None = None) -> list[c.Event]:
        return [m for m in self.messages if isinstance(m, c.Event) and (kind is None or m.kind == kind)]

    @property
    def state(self) -> State:
        return self.loop.supervisor.state
