"""The Modbus driver against `pamlab rig-emulator` running as a separate process over TCP on localhost.

Reads use a 2 ms deadline (a 500 Hz tick); bounds on time are generous, the machine is shared. Nothing
here depends on a sleep being short: waits poll for a condition, and the one check of "within 50 ms" is
the device's own measurement of how long the counter had been silent.
"""

import contextlib
import math
import os

import pytest
from pymodbus.client import ModbusTcpClient

from app.control.drivers import DriverConfig, DriverFault, RigLost, Sample, StaleRead, make_driver
from app.control.drivers.modbus import ModbusDriver, ModbusSettings
from app.rig import registers as r
from app.rig.emulator_process import start_emulator
from app.rig.lock import RigBusy
from pamcore.plant import default_plant
from pamcore.sim import initial_state
from tests.app.rig.conftest import wait_until

DEADLINE_S = 0.002
MAP = r.RegisterMap()


def open_driver(emulator, **settings) -> ModbusDriver:
    return ModbusDriver(ModbusSettings(port=emulator.port, **settings), dt=0.002)


def fresh(driver: ModbusDriver, attempts: int = 200) -> Sample:
    """The next fresh sample, riding out the odd stale read a loaded machine causes."""
    for _ in range(attempts):
        try:
            return driver.read(DEADLINE_S)
        except StaleRead:
            pass
    raise AssertionError(f"no fresh sample in {attempts} reads")


class Observer:
    """A second Modbus client that only reads (function 3): it never feeds the watchdog."""

    def __init__(self, emulator) -> None:
        self.client = ModbusTcpClient("127.0.0.1", port=emulator.port, timeout=5)
        assert self.client.connect()

    def status(self) -> r.DeviceStatus:
        reply = self.client.read_holding_registers(MAP.status_base, count=r.STATUS_COUNT, device_id=1)
        return MAP.decode_status(reply.registers)

    def close(self) -> None:
        self.client.close()


def test_round_trip_scales_angle_pressure_and_valve_command(emulator):
    emulator.http("POST", "/payload", {"payload_kg": 0})
    # before the driver opens: on a clean clone this compiles, and a driver left without exchanges for the
    # watchdog's time is tripped by the device
    params = default_plant()
    hold_pa = initial_state(params, math.radians(10.0), 0.0)[2] - params.valve.atmosphere_pa
    driver = make_driver("modbus", DriverConfig(dt=0.002, rest_angle_rad=0.0, options={"port": emulator.port}))
    assert isinstance(driver, ModbusDriver) and not driver.capabilities.simulated and driver.safe_output_v == 0.0
    try:
        first = fresh(driver)
        assert math.degrees(first.theta) == pytest.approx(10.0, abs=0.5)
        assert first.pressure_gauge == pytest.approx(hold_pa, abs=10e3)
        assert first.device_time_s == pytest.approx(first.counter * 0.0005, abs=1e-9)
        second = fresh(driver)
        assert second.counter > first.counter
        observer = Observer(emulator)
        for command_v, applied_v in ((0.1234, 0.123), (-0.3, -0.3), (7.0, 5.0), (math.nan, 0.0)):
            driver.write(command_v)
            fresh(driver)  # carries the command (one tick late, by design); the device applies it at its next step
            wait_until(lambda v=applied_v: observer.status().valve_applied_v == pytest.approx(v, abs=1e-3))
            assert observer.status().bits == r.StatusBit.READY
        observer.close()
        driver.write(0.0)
        fresh(driver)
        info = driver.info()
        assert info["name"] == "modbus" and info["address"] == f"127.0.0.1:{emulator.port}/1"
        assert info["link"] == "up" and info["device_status"] == "READY"
        assert 0 < info["rtt_p50_ms"] <= info["rtt_p99_ms"]
    finally:
        driver.close()


@pytest.fixture
def real_watchdog_emulator(tmp_path):
    emulator = start_emulator(log=tmp_path / "emu.log")  # the real 50 ms watchdog
    yield emulator
    emulator.stop()


def test_device_watchdog_centres_the_valve_within_50_ms_and_only_the_clear_command_releases_it(
    real_watchdog_emulator,
):
    emulator = real_watchdog_emulator
    driver = open_driver(emulator)
    observer = Observer(emulator)
    try:
        driver.write(0.8)
        wait_until(lambda: fresh(driver) and observer.status().valve_applied_v == pytest.approx(0.8, abs=1e-3))
        # the control loop stops: no more exchanges, the counter stands still
        status = wait_until(lambda: (s := observer.status()).bits & r.StatusBit.WATCHDOG_TRIPPED and s)
        assert status.valve_applied_v == 0.0 and status.bits & r.StatusBit.VALVE_HELD
        assert not status.bits & r.StatusBit.READY
        trip = emulator.state()["trips"][-1]
        # measured by the device on its own clock; the slack is for a device process held up by the OS
        assert 50.0 <= trip["silent_for_ms"] <= 50.0 + 30.0
        answers = []
        for _ in range(20):  # a counter that moves again does not clear the latch
            try:
                driver.read(DEADLINE_S)
                answers.append("fresh sample")
            except StaleRead:
                continue  # a reply late on a loaded machine says nothing about the latch
            except DriverFault as exc:
                answers.append("tripped" if "WATCHDOG_TRIPPED" in str(exc) else str(exc))
        assert len(answers) >= 10 and set(answers) == {"tripped"}, answers
        assert driver.info()["link"] == "device fault"
        assert observer.status().bits & r.StatusBit.WATCHDOG_TRIPPED
        driver.clear_fault()  # the fault-clear procedure: centre, live counter, FAULT_RESET edge
        assert observer.status().bits == r.StatusBit.READY
        assert fresh(driver).counter > 0
    finally:
        observer.close()
        driver.close()


@pytest.mark.timing  # 5 ms of added latency against the read deadline: a starved emulator answers late anyway
def test_added_latency_makes_reads_stale_and_the_link_recovers_when_it_goes(emulator):
    driver = open_driver(emulator)
    try:
        fresh(driver)
        emulator.faults(latency_ms=5)
        for _ in range(5):
            with pytest.raises(StaleRead, match="no reply"):
                driver.read(DEADLINE_S)
        assert driver.info()["stale_reads"] >= 5 and driver.info()["link"] == "up"
        emulator.faults(latency_ms=0)
        # the late replies still on the wire are skipped by transaction id; then the reads are fresh again
        assert fresh(driver, attempts=50).counter > 0
    finally:
        driver.close()


def test_dropped_replies_are_stale_reads_not_a_lost_link(emulator):
    driver = open_driver(emulator)
    try:
        fresh(driver)
        emulator.faults(drop_probability=1.0)
        for _ in range(3):
            with pytest.raises(StaleRead):
                driver.read(DEADLINE_S)
        emulator.faults(drop_probability=0.0)
        assert fresh(driver, attempts=50).counter > 0
    finally:
        driver.close()


@pytest.mark.parametrize("how", ["killed", "disconnected"])
def test_a_lost_device_is_a_driver_fault_within_three_reads(emulator, how):
    driver = open_driver(emulator)
    try:
        fresh(driver)
        if how == "killed":
            emulator.kill()
        else:
            emulator.faults(disconnect_s=10)
        outcomes = []
        for _ in range(3):
            try:
                driver.read(DEADLINE_S)
                outcomes.append("sample")
            except StaleRead:
                outcomes.append("stale")
            except DriverFault:
                outcomes.append("fault")
                break
        assert outcomes[-1] == "fault", outcomes
        with pytest.raises(DriverFault, match="link down"):  # stays down, with no I/O, until cleared
            driver.read(DEADLINE_S)
        assert driver.info()["link"] == "down"
        driver.write_safe()  # must not raise
    finally:
        driver.close()


def test_a_frozen_sensor_stops_the_device_counter_so_every_read_is_stale(emulator):
    driver = open_driver(emulator)
    observer = Observer(emulator)
    try:
        fresh(driver)
        emulator.faults(frozen=True)
        frozen_at = observer.status().sample_count
        with contextlib.suppress(StaleRead):
            driver.read(DEADLINE_S)  # the last sample before the freeze is new to the driver
        stale = 0
        for _ in range(20):
            try:
                driver.read(DEADLINE_S)
            except StaleRead as exc:
                stale += 1
                assert "again" in str(exc) or "no reply" in str(exc)
        assert stale == 20
        assert observer.status().sample_count == frozen_at
        emulator.faults(frozen=False)
        assert fresh(driver).counter > frozen_at
    finally:
        observer.close()
        driver.close()


def test_a_sensor_spike_reaches_the_sample(emulator):
    driver = open_driver(emulator)
    try:
        fresh(driver)
        emulator.faults(spike_angle_deg=20.0, spike_samples=20_000)  # 10 s at 2 kHz
        # the first read may still bring the sample taken before the spike began
        wait_until(lambda: math.degrees(fresh(driver).theta) == pytest.approx(30.0, abs=0.5), timeout_s=5.0)
    finally:
        driver.close()


def test_a_second_driver_on_the_same_rig_is_refused_naming_the_first(emulator):
    first = open_driver(emulator)
    try:
        with pytest.raises(RigBusy, match=f"pid {os.getpid()}"):
            open_driver(emulator)
        fresh(first)  # the refusal did not disturb the holder
    finally:
        first.close()
    open_driver(emulator).close()  # closed: free again


def test_a_carried_person_is_felt_in_the_pressure(tmp_path):
    emulator = start_emulator("--payload-kg", "23", log=tmp_path / "emu.log")
    try:
        params = default_plant()
        hold_pa = initial_state(params, math.radians(10.0), 23.0)[2] - params.valve.atmosphere_pa
        driver = open_driver(emulator)
        try:
            assert fresh(driver).pressure_gauge == pytest.approx(hold_pa, abs=10e3)
        finally:
            driver.close()
    finally:
        emulator.stop()


def test_an_unreachable_rig_fails_clearly_and_frees_its_lock(emulator):
    port = emulator.port
    emulator.stop()
    for _ in range(2):  # the second attempt is not refused by a lock the first one left behind
        with pytest.raises(DriverFault, match="cannot connect"):
            ModbusDriver(ModbusSettings(port=port, connect_timeout_s=1.0), dt=0.002)


def test_a_rate_above_the_rigs_is_refused_before_any_io():
    with pytest.raises(ValueError, match="PAMLAB_CONTROL_RATE_HZ"):
        ModbusDriver(ModbusSettings(port=9, max_rate_hz=500), dt=0.001)


@pytest.mark.parametrize("cause", ["sensor_fault", "device_fault"])
def test_a_device_fault_bit_is_a_driver_fault_and_clears_only_once_its_cause_has_gone(emulator, cause):
    driver = open_driver(emulator, reset_timeout_s=0.3)
    try:
        fresh(driver)
        emulator.faults(**{cause: True})
        with pytest.raises(DriverFault, match=cause.upper()) as raised:
            for _ in range(200):
                with contextlib.suppress(StaleRead):
                    driver.read(DEADLINE_S)
        assert not isinstance(raised.value, RigLost)  # the rig is there and says what is wrong: a run fails
        assert driver.info()["link"] == "device fault"
        with pytest.raises(DriverFault, match="did not clear"):
            driver.clear_fault()  # refused while the cause is there
        emulator.faults(**{cause: False})
        driver.clear_fault()
        assert math.isfinite(fresh(driver).theta)
    finally:
        driver.close()


def test_the_emulated_payload_reaches_the_sample_and_the_drivers_figures(emulator):
    emulator.http("POST", "/payload", {"payload_kg": 23, "ramp_s": 0})
    driver = open_driver(emulator)
    try:
        assert fresh(driver).payload_kg == pytest.approx(23.0, abs=0.01)
        info = driver.info()
        assert info["payload_kg"] == pytest.approx(23.0, abs=0.01) and info["payload_source"] == "device"
    finally:
        driver.close()


def test_a_restarted_emulator_is_a_lost_rig(emulator):
    driver = open_driver(emulator)
    try:
        fresh(driver)
        emulator.stop()
        with pytest.raises(RigLost):
            for _ in range(200):
                with contextlib.suppress(StaleRead):
                    driver.read(DEADLINE_S)
    finally:
        driver.close()
