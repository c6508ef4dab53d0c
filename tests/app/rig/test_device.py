"""The emulated device on a clock the test drives: watchdog, fault clearing, sensor faults. Deterministic."""

import math

import pytest

from app.rig import registers as r
from app.rig.device import PayloadStep, RigDevice
from pamcore.plant import default_plant
from pamcore.sim import initial_state

MAP = r.RegisterMap()
RATE_HZ = 2000.0
DT = 1.0 / RATE_HZ


class Bench:
    """A device and a controller that writes its command block the way the server does."""

    def __init__(self, **kwargs) -> None:
        self.device = RigDevice(default_plant(), math.radians(10.0), 0.0, RATE_HZ, **kwargs)
        self.t = 0.0
        self.watchdog = 0

    def write(self, u_v: float, control: int = 0, *, feed: bool = True) -> None:
        if feed:
            self.watchdog += 1
        self.device.bank.write(MAP.command_base, MAP.encode_command(u_v, self.watchdog, control))

    def run(self, seconds: float) -> None:
        for _ in range(round(seconds / DT)):
            self.t += DT
            self.device.step(self.t)

    def status(self) -> r.DeviceStatus:
        return MAP.decode_status(self.device.bank.words[MAP.status_base : MAP.status_base + r.STATUS_COUNT])

    def arm(self) -> None:
        self.write(0.0)
        self.run(0.001)
        self.write(0.0, r.ControlBit.FAULT_RESET)
        self.run(0.001)
        self.write(0.0)
        self.run(0.001)


def test_powers_up_tripped_with_the_valve_held_and_arms_on_the_reset_edge():
    bench = Bench()
    bench.run(0.01)
    assert bench.status().bits == r.StatusBit.WATCHDOG_TRIPPED | r.StatusBit.VALVE_HELD
    bench.arm()
    assert bench.status().bits == r.StatusBit.READY
    bench.write(1.5)
    bench.run(0.001)
    assert bench.status().valve_applied_v == pytest.approx(1.5, abs=1e-3)


def test_watchdog_holds_the_valve_at_centre_within_50_ms_and_latches():
    bench = Bench()
    bench.arm()
    for _ in range(40):  # a live controller: a new counter every 2 ms
        bench.write(0.8)
        bench.run(0.002)
    assert bench.status().valve_applied_v == pytest.approx(0.8, abs=1e-3)
    bench.write(0.8)  # the last counter: the device sees it at its next step
    stopped_at = bench.t + DT
    bench.run(0.049)
    assert bench.status().bits & r.StatusBit.READY  # 49 ms: still alive
    bench.run(0.002)
    status = bench.status()
    assert status.bits & r.StatusBit.WATCHDOG_TRIPPED and status.bits & r.StatusBit.VALVE_HELD
    assert status.valve_applied_v == 0.0
    trip = bench.device.trips[-1]
    assert 0.050 <= trip.at_s - stopped_at <= 0.050 + DT + 1e-9
    for _ in range(20):  # the counter moving again does not release it
        bench.write(0.8)
        bench.run(0.002)
    assert bench.status().bits & r.StatusBit.WATCHDOG_TRIPPED and bench.status().valve_applied_v == 0.0


def test_a_reset_is_refused_off_centre_or_from_a_dead_controller():
    bench = Bench()
    bench.write(0.0)
    bench.run(0.001)
    bench.write(1.0, r.ControlBit.FAULT_RESET)  # the valve would jump when released
    bench.run(0.001)
    assert bench.status().bits & r.StatusBit.WATCHDOG_TRIPPED and bench.device.resets_refused == 1
    bench.write(0.0)
    bench.run(0.2)  # the counter then stands still for 200 ms
    bench.write(0.0, r.ControlBit.FAULT_RESET, feed=False)
    bench.run(0.001)
    assert bench.status().bits & r.StatusBit.WATCHDOG_TRIPPED and bench.device.resets_refused == 2
    bench.write(0.0, r.ControlBit.FAULT_RESET)  # held high is not a new edge
    bench.run(0.001)
    assert bench.device.resets_refused == 2 and not bench.status().bits & r.StatusBit.READY


def test_a_frozen_sensor_stops_the_sample_counter_and_a_spike_shows_once_per_sample():
    bench = Bench()
    bench.run(0.01)
    count = bench.status().sample_count
    assert count == pytest.approx(0.01 * RATE_HZ, abs=1)
    bench.device.faults.frozen = True
    bench.run(0.01)
    assert bench.status().sample_count == count
    bench.device.faults.frozen = False
    bench.device.faults.spike_angle_rad, bench.device.faults.spike_samples_left = math.radians(20.0), 3
    bench.run(DT * 3)
    assert math.degrees(bench.status().angle_rad) == pytest.approx(30.0, abs=0.5)
    bench.run(DT)
    assert math.degrees(bench.status().angle_rad) == pytest.approx(10.0, abs=0.5)


def test_sensors_are_scaled_and_a_scheduled_payload_arrives_on_time():
    params = default_plant()
    bench = Bench(payload_schedule=[PayloadStep(0.05, 23.0, 0.0)])
    hold_pa = initial_state(params, math.radians(10.0), 0.0)[2] - params.valve.atmosphere_pa
    bench.run(0.002)
    status = bench.status()
    assert math.degrees(status.angle_rad) == pytest.approx(10.0, abs=0.5)
    assert status.pressure_gauge_pa == pytest.approx(hold_pa, abs=10e3)
    assert status.sample_period_s == pytest.approx(DT, abs=1e-6)
    bench.run(0.047)
    assert bench.device.rig.payload_kg == 0.0
    bench.run(0.002)
    assert bench.device.rig.payload_kg == 23.0


@pytest.mark.parametrize(
    "cause, bit", [("sensor_fault", r.StatusBit.SENSOR_FAULT), ("device_fault", r.StatusBit.DEVICE_FAULT)]
)
def test_a_sensor_or_device_fault_holds_the_valve_latches_and_clears_only_once_its_cause_has_gone(cause, bit):
    bench = Bench()
    bench.arm()
    bench.write(1.5)
    bench.run(0.002)
    setattr(bench.device.faults, cause, True)
    bench.write(1.5)
    bench.run(0.001)
    status = bench.status()
    assert bit in status.bits and r.StatusBit.VALVE_HELD in status.bits and r.StatusBit.READY not in status.bits
    assert status.valve_applied_v == 0.0
    bench.arm()  # the fault-clear procedure while the cause is there: refused
    assert bit in bench.status().bits and bench.device.resets_refused >= 1
    setattr(bench.device.faults, cause, False)
    bench.run(0.001)
    assert bit in bench.status().bits  # latched: the cause going does not arm the device by itself
    bench.arm()
    assert bench.status().bits == r.StatusBit.READY


def test_the_echoed_registers_of_a_reply_are_the_previous_transactions():
    # a function-23 reply reads the status block the device's last scan wrote: the command written in the same
    # transaction shows only after the next scan (docs/modbus.md)
    bench = Bench()
    bench.arm()
    echoes = []
    for _ in range(5):
        bench.write(0.2)  # the transaction's write ...
        echoes.append((bench.watchdog, bench.status().watchdog_echo))  # ... and its read, before a scan
        bench.run(DT)  # scans between transactions (2 kHz against a 500-Hz or 1-kHz controller)
    assert all(echo == written - 1 for written, echo in echoes)


def test_the_status_block_carries_the_emulated_payload():
    bench = Bench(payload_schedule=[PayloadStep(0.0, 23.0, 0.0)])
    bench.run(0.002)
    assert bench.status().payload_kg == pytest.approx(23.0, abs=0.01)


def test_only_the_two_blocks_are_mapped_and_the_status_block_is_read_only():
    bank = Bench().device.bank
    assert bank.read(MAP.status_base, r.STATUS_COUNT) is not None
    assert bank.read(MAP.command_base, r.COMMAND_COUNT) is not None
    assert bank.read(MAP.command_base + r.COMMAND_COUNT, 1) is None  # between the blocks
    assert bank.read(MAP.status_base, r.STATUS_COUNT + 1) is None  # past the status block
    assert bank.read(MAP.command_base, MAP.status_base + 1) is None  # across both
    assert not bank.write(MAP.status_base, [0])
    assert bank.write(MAP.command_base + r.CONTROL, [0])
