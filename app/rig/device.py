"""The emulated I/O controller: pamcore's plant behind the register map, with a device watchdog and the
faults a real link and sensor show.

It behaves like a valve controller, not like a simulator object: it samples and steps on its own clock
(the emulator calls step() at its fixed rate, whatever the requests do), and it holds the valve at its
closed centre unless a controller keeps the watchdog counter moving. It powers up tripped: a controller
must clear the trip (docs/modbus.md, fault-clear procedure) before the valve follows its commands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.rig import registers as r
from app.rig.modbus_server import Block, Delivery, RegisterBank
from pamcore.plant import PlantParams
from pamcore.rig import SimulatedRig


@dataclass
class Faults:
    """What the emulator does wrong on purpose. Latency and drops act on requests, the rest on sensors."""

    latency_s: float = 0.0
    jitter_s: float = 0.0  # uniform in [0, jitter] added to the latency
    drop_probability: float = 0.0
    frozen: bool = False  # the sensors stop sampling: values and the sample counter stand still
    spike_angle_rad: float = 0.0
    spike_samples_left: int = 0
    # the causes of the device's own fault bits (docs/modbus.md): while one is present the device holds the
    # valve and latches its bit, and a fault reset is refused until it has gone
    sensor_fault: bool = False  # a wire break, a transducer out of range
    device_fault: bool = False  # supply pressure lost, amplifier fault

    def as_dict(self) -> dict[str, Any]:
        return {
            "latency_ms": self.latency_s * 1e3,
            "jitter_ms": self.jitter_s * 1e3,
            "drop_probability": self.drop_probability,
            "frozen": self.frozen,
            "spike_angle_deg": math.degrees(self.spike_angle_rad) if self.spike_samples_left else 0.0,
            "spike_samples_left": self.spike_samples_left,
            "sensor_fault": self.sensor_fault,
            "device_fault": self.device_fault,
        }


@dataclass
class Trip:
    at_s: float  # device clock
    silent_for_s: float  # how long the counter had not changed when the device tripped


@dataclass
class PayloadStep:
    at_s: float
    payload_kg: float
    ramp_s: float


@dataclass
class RigDevice:
    params: PlantParams
    rest_angle_rad: float
    payload_kg: float
    rate_hz: float
    seed: int = 0
    register_map: r.RegisterMap = field(default_factory=r.RegisterMap)
    watchdog_timeout_s: float = r.WATCHDOG_TIMEOUT_S
    payload_schedule: list[PayloadStep] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.dt = 1.0 / self.rate_hz
        self.rig = SimulatedRig(
            self.params, theta=self.rest_angle_rad, payload_kg=self.payload_kg, dt=self.dt, seed=self.seed
        )
        m = self.register_map
        # only the two blocks are mapped; the status block is the device's own, so clients may only read it
        self.bank = RegisterBank(
            blocks=[Block(m.command_base, r.COMMAND_COUNT, True), Block(m.status_base, r.STATUS_COUNT, False)]
        )
        self.bank.on_write = self._on_write
        self.faults = Faults()
        self._link_rng = np.random.default_rng(self.seed + 1)
        self.steps = 0
        self.sample_count = 0
        self.armed = False
        self.tripped = True  # powered up without a controller
        self.fault_bits = r.StatusBit(0)  # SENSOR_FAULT, DEVICE_FAULT as latched (cleared by a fault reset)
        self.trips: list[Trip] = []
        self.resets_refused = 0
        self._reset_requested = False
        self._last_watchdog = 0  # the register's power-up value: only a change counts as a live controller
        self._last_alive_s = -math.inf
        self._scans = 0
        self.applied_v = 0.0
        self._angle_rad, self._pressure_pa = self.rest_angle_rad, 0.0
        self.payload_schedule = sorted(self.payload_schedule, key=lambda p: p.at_s)
        self._sample()
        self._publish(0)

    # -- registers --------------------------------------------------------------------------------
    def _on_write(self, address: int, values: list[int]) -> None:
        """A 0 -> 1 edge of FAULT_RESET is caught as the write lands, so no scan can miss a short pulse."""
        control = self.register_map.command_base + r.CONTROL
        if address <= control < address + len(values):
            before = self.bank.words[control] & r.ControlBit.FAULT_RESET
            after = values[control - address] & r.ControlBit.FAULT_RESET
            if after and not before:
                self._reset_requested = True

    def _command(self) -> tuple[float, int, int]:
        base = self.register_map.command_base
        return self.register_map.decode_command(self.bank.words[base : base + r.COMMAND_COUNT])

    # -- one device cycle -------------------------------------------------------------------------
    def step(self, now_s: float, scan: bool = True) -> None:
        """One sensor sample and one plant step of dt; now_s is the device clock (kept with a trip).

        The watchdog counts the device's own scans (a step with its I/O), as a PLC's does: 50 ms is 100
        scans at 2 kHz. When the emulator's process was held up it runs the plant's missed steps at once to
        keep real time; those are not scans (scan=False): no request could arrive between them, so they
        are not time in which the controller failed to show."""
        t = self.steps * self.dt
        if scan:
            self._scans += 1
        scan_s = self._scans * self.dt
        while self.payload_schedule and self.payload_schedule[0].at_s <= t:
            change = self.payload_schedule.pop(0)
            self.rig.change_payload(change.payload_kg, change.ramp_s)
        u_cmd, watchdog, _ = self._command()
        if watchdog != self._last_watchdog:
            self._last_watchdog = watchdog
            self._last_alive_s = scan_s
        silent_s = scan_s - self._last_alive_s
        if self._reset_requested:
            self._reset_requested = False
            self._try_reset(u_cmd, silent_s)
        if self.armed and silent_s >= self.watchdog_timeout_s:
            self.armed, self.tripped = False, True
            self.trips.append(Trip(now_s, silent_s))
        self.latch_faults()
        self.applied_v = min(max(u_cmd, -r.VALVE_LIMIT_V), r.VALVE_LIMIT_V) if self.armed else 0.0
        self._sample()
        self.rig.apply(self.applied_v)
        self.steps += 1
        self._publish(watchdog)

    def latch_faults(self) -> None:
        """A present cause latches its fault bit, and a device that cannot run holds the valve at its centre."""
        causes = self._fault_causes()
        if causes:
            self.fault_bits |= causes
            self.armed = False

    def _fault_causes(self) -> r.StatusBit:
        bits = r.StatusBit(0)
        if self.faults.sensor_fault:
            bits |= r.StatusBit.SENSOR_FAULT
        if self.faults.device_fault:
            bits |= r.StatusBit.DEVICE_FAULT
        return bits

    def _try_reset(self, u_cmd: float, silent_s: float) -> None:
        # the valve must not jump when the hold is released, a dead controller cannot clear a trip, and a fault
        # whose cause is still there stays latched
        if silent_s < self.watchdog_timeout_s and abs(u_cmd) <= r.RESET_CENTRE_BAND_V and not self._fault_causes():
            self.armed, self.tripped = True, False
            self.fault_bits = r.StatusBit(0)
        else:
            self.resets_refused += 1

    def _sample(self) -> None:
        if self.faults.frozen:
            return
        sensors = self.rig.sense()
        angle = sensors.theta
        if self.faults.spike_samples_left > 0:
            angle += self.faults.spike_angle_rad
            self.faults.spike_samples_left -= 1
        self._angle_rad, self._pressure_pa = angle, sensors.pressure_gauge
        self.sample_count = (self.sample_count + 1) & 0xFFFFFFFF

    def _publish(self, watchdog: int) -> None:
        bits = r.StatusBit(0)
        if self.armed:
            bits |= r.StatusBit.READY
        else:
            bits |= r.StatusBit.VALVE_HELD
        if self.tripped:
            bits |= r.StatusBit.WATCHDOG_TRIPPED
        bits |= self.fault_bits
        status = r.DeviceStatus(
            bits=bits,
            sample_count=self.sample_count,
            angle_rad=self._angle_rad,
            pressure_gauge_pa=self._pressure_pa,
            valve_applied_v=self.applied_v,
            watchdog_echo=watchdog,
            sample_period_s=self.dt,
            payload_kg=self.rig.payload_kg,  # the emulated person, as a load cell would weigh them
        )
        base = self.register_map.status_base
        self.bank.words[base : base + r.STATUS_COUNT] = self.register_map.encode_status(status)

    # -- the link ---------------------------------------------------------------------------------
    def deliver(self) -> Delivery:
        """How the next request fares on the link (the server asks once per request)."""
        f = self.faults
        delay = f.latency_s + (float(self._link_rng.uniform(0.0, f.jitter_s)) if f.jitter_s > 0 else 0.0)
        drop = f.drop_probability > 0 and float(self._link_rng.random()) < f.drop_probability
        return Delivery(delay_s=delay, drop=drop)

    def change_payload(self, payload_kg: float, ramp_s: float) -> None:
        self.rig.change_payload(payload_kg, ramp_s)

    def state(self) -> dict[str, Any]:
        u_cmd, watchdog, control = self._command()
        return {
            "time_s": self.steps * self.dt,
            "rate_hz": self.rate_hz,
            "sample_count": self.sample_count,
            "payload_kg": self.rig.payload_kg,
            "theta_deg": math.degrees(self.rig.theta),
            "pressure_gauge_kpa": (self.rig.pressure_abs - self.params.valve.atmosphere_pa) / 1e3,
            "valve_command_v": u_cmd,
            "valve_applied_v": self.applied_v,
            "watchdog": watchdog,
            "control": control,
            "armed": self.armed,
            "watchdog_tripped": self.tripped,
            "fault_bits": [b.name for b in r.StatusBit if b in self.fault_bits],
            "trips": [{"at_s": t.at_s, "silent_for_ms": t.silent_for_s * 1e3} for t in self.trips],
            "resets_refused": self.resets_refused,
            "faults": self.faults.as_dict(),
        }
