"""The loop's sensing: the driver read once per tick, stale samples counted toward FAULT, the fresh sample a
command decides on, and the payload the rig says is on the arm."""

from __future__ import annotations

import math

from app.control.drivers import DriverFault, RigLost, StaleRead
from app.control.proc.state import LoopState, Refused
from app.control.shared.commands import RefusalCode
from app.control.shared.safety import LATCHED, State

# a command that decides on where the arm is (reset, start, lower) takes this tick's sample, or one at most
# this many ticks old: never the last value before a lost link (NaN) or a silence (seconds old)
FRESH_SAMPLE_TICKS = 3


class Sensing(LoopState):
    def _fresh_reading(self, wall: float, what: str) -> tuple[float, float]:
        """The angle and pressure a command decides on: this tick's sample (read now if the tick has not read
        yet), or one at most FRESH_SAMPLE_TICKS old; refused if the rig has none, or faults on the read."""
        before = self.supervisor.state
        reading = self._read(wall)
        if self.supervisor.state != before and self.supervisor.state in LATCHED:
            raise Refused(RefusalCode.STATE, f"cannot {what}: {self.supervisor.reason}")
        if self._fresh_tick is None:
            raise Refused(RefusalCode.STATE, f"cannot {what}: no sample from the rig yet")
        age = self.tick_count - self._fresh_tick
        if age > FRESH_SAMPLE_TICKS:
            raise Refused(RefusalCode.STATE, f"cannot {what}: no fresh sample from the rig for {age * self.dt:.3f} s")
        return reading

    def _read(self, wall: float, *, again: bool = False) -> tuple[float, float]:
        """This tick's angle and pressure, read from the driver once per tick (a command that needs them
        reads them first, the tick then uses the same; `again` reads once more); a stale read keeps the last
        sample and counts toward FAULT."""
        if self._read_tick == self.tick_count and not again:
            return self._tick_reading
        self._read_tick = self.tick_count
        self._tick_reading = self._read_driver(wall)
        return self._tick_reading

    def _read_driver(self, wall: float) -> tuple[float, float]:
        try:
            sample = self.driver.read(self._read_deadline_s)
        except StaleRead:
            sample = None
        except DriverFault as exc:
            # the rig itself gone (restarted, powered off) aborts a run; anything else fails it
            self._fault(
                f"driver read failed: {exc}", wall, run_status="aborted" if isinstance(exc, RigLost) else "failed"
            )
            self._last_theta = self._last_pressure = math.nan
            return math.nan, math.nan
        last = self._last_sample
        if sample is not None and last is not None:
            repeated = (
                sample.counter == last.counter
                if self.capabilities.sample_counter
                else (sample.theta == last.theta and sample.pressure_gauge == last.pressure_gauge)
            )
            if repeated:
                sample = None
        if sample is None:
            self._run_stale_reads += 1
        trip = self.supervisor.stale(sample is None)
        if trip and self.supervisor.state != State.FAULT:
            self._fault(trip.reason, wall)
        if sample is None:
            return self._last_theta, self._last_pressure
        self._fresh_tick = self.tick_count
        self._last_sample = sample
        self._last_theta, self._last_pressure = sample.theta, sample.pressure_gauge
        return sample.theta, sample.pressure_gauge

    def _sample_time_s(self) -> float:
        """When the last sample was taken: on the device's clock where the driver has one, else on the loop's."""
        last = self._last_sample
        if last is not None and last.device_time_s is not None:
            return last.device_time_s
        return self.tick_count * self.dt

    def _payload_kg(self) -> float:
        """The payload on the arm as the rig says it (simulated; a device's load cell, or the emulator's person);
        where it cannot say, the payload the controller assumes."""
        last = self._last_sample
        if last is not None and last.payload_kg is not None:
            return last.payload_kg
        return self._payload_driver.payload_kg if self._payload_driver is not None else self.model_payload_kg
