"""Fault injection, tick by tick: every fault ends in its named state, with the safe output on the
driver, the state change recorded and the run ended."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from app.control.drivers import DriverFault, RigLost, Sample, StaleRead
from app.control.proc.loop import FRESH_SAMPLE_TICKS
from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.control.shared.safety import Limits, State
from pamcore.trajectory import lift_hold_return
from tests.support.loop import DT, LoopHarness, SpyDriver

LIFT = lift_hold_return(rest_s=0.5, lift_s=4.0, hold_s=1.0, return_s=4.0, final_rest_s=0.5)


class Bench(LoopHarness):
    """The harness on a SpyDriver, with a run started into its lift and the checks of a run's end."""

    driver: SpyDriver

    def __init__(self, limits: Limits | None = None) -> None:
        super().__init__(SpyDriver(), limits)

    def start(self, controller: str = "ff+pid", payload_kg: float = 23.0, ticks: int = 2000) -> None:
        self.step(20)
        self.step(commands=[c.StartRun(1, LIFT, controller, {}, payload_kg, "op")])
        assert self.ack().ok
        self.step(ticks)  # into the lift: the valve is working
        assert abs(self.driver.commands[-1]) > 0.0

    def assert_ended(self, state: State, reason: str, status: str) -> None:
        assert self.state == state
        assert reason in self.loop.supervisor.reason
        change = self.events("state")[-1]
        assert change.data["new"] == state.name and reason in change.data["reason"]
        ended = self.events("run_ended")
        assert [e.run_id for e in ended] == [1] and ended[0].data["status"] == status
        # the valve is at its closed centre from the fault on, and stays there
        assert self.driver.commands[-1] == 0.0
        assert all(r[INDEX["u"]] == 0.0 and r[INDEX["state"]] == state for r in self.rows[-50:])


def test_an_exception_in_the_controller_faults_with_the_safe_output():
    bench = Bench()
    bench.start()

    def broken(*_args: Any) -> Any:
        raise ZeroDivisionError("gain schedule divided by zero")

    bench.loop.controller.update = broken  # type: ignore[method-assign]
    bench.step()
    assert bench.driver.safe_writes == 1  # written at once, in the failing tick
    bench.step(100)
    bench.assert_ended(State.FAULT, "ZeroDivisionError: gain schedule divided by zero", "failed")


@pytest.mark.parametrize("error", [ValueError("garbled frame"), DriverFault("DAQ gone")])
def test_an_exception_in_the_drivers_read_faults(error):
    bench = Bench()
    bench.start()
    bench.driver.read_error = error
    bench.step(100)
    bench.assert_ended(State.FAULT, str(error), "failed")


def test_an_exception_in_the_drivers_write_faults_and_writes_the_safe_output():
    bench = Bench()
    bench.start()
    bench.driver.write_error = OSError("amplifier not answering")
    bench.step()
    bench.driver.write_error = None
    assert bench.driver.safe_writes >= 1
    bench.step(100)
    bench.assert_ended(State.FAULT, "amplifier not answering", "failed")


def test_a_nan_controller_output_holds_through_the_state_change():
    bench = Bench()
    bench.start()
    real = bench.loop.controller.update

    def nan_output(*args: Any) -> Any:
        command = real(*args)
        return type(command)(**{**command.__dict__, "u": math.nan})

    bench.loop.controller.update = nan_output  # type: ignore[method-assign]
    bench.step(100)
    bench.assert_ended(State.HOLD, "non-finite controller output", "stopped")


def test_a_nan_reading_holds_and_a_lower_then_is_refused_not_fatal():
    bench = Bench()
    bench.start()
    bench.driver.override = lambda s, k: Sample(math.nan, s.pressure_gauge, s.counter)
    bench.step(50)
    bench.assert_ended(State.HOLD, "non-finite sensor value", "stopped")
    bench.step(commands=[c.Lower(math.radians(10.0), math.radians(5.0), "op")])
    ack = bench.ack()
    assert not ack.ok and "not finite" in (ack.error or "")
    bench.step(100)
    assert bench.state == State.HOLD and bench.driver.commands[-1] == 0.0


def test_following_error_holds():
    bench = Bench(Limits(following_error_deg=10.0, following_error_s=0.5))
    bench.start(ticks=600)
    # the arm stops following: the encoder reports it stuck where it is
    stuck = bench.rows[-1][INDEX["theta"]]
    bench.driver.override = lambda s, k: Sample(stuck, s.pressure_gauge, s.counter)
    bench.step(4000)
    bench.assert_ended(State.HOLD, "following error", "stopped")
    trip = next(e for e in bench.events("state") if e.data["new"] == "HOLD")
    # the lift rises 17.5 deg/s from the stuck angle: 10 deg behind after 0.57 s, then 0.5 s more
    assert (trip.tick - 20 - 600) * DT == pytest.approx(0.57 + 0.5, abs=0.15)


def test_over_speed_holds():
    bench = Bench()
    bench.start()
    base = bench.rows[-1][INDEX["theta"]]
    # the encoder sees the arm falling at 150 deg/s
    bench.driver.override = lambda s, k: Sample(
        base - math.radians(150.0) * (k - 2020) * DT, s.pressure_gauge, s.counter
    )
    bench.step(200)
    bench.assert_ended(State.HOLD, "over-speed", "stopped")


def test_over_speed_is_timed_by_the_devices_clock():
    bench = Bench()
    bench.start()
    base = bench.rows[-1][INDEX["theta"]]
    # the device's clock runs at half the loop's ticks (its samples 0.5 ms apart in its time): the fall of
    # 75 deg/s counted in ticks is 150 deg/s
    bench.driver.override = lambda s, k: Sample(
        base - math.radians(75.0) * (k - 2020) * DT, s.pressure_gauge, k, 10.0 + 0.5 * k * DT
    )
    bench.step(200)
    bench.assert_ended(State.HOLD, "over-speed: 150 deg/s", "stopped")


def test_a_stall_between_two_device_samples_is_not_over_speed():
    bench = Bench()
    bench.start()
    base, first = bench.rows[-1][INDEX["theta"]], len(bench.driver.commands)
    stall_s = 0.17  # the loop did not run for 170 ms (this VM's worst): one tick, 170 ms of the device's clock

    def rising(sample: Sample, k: int) -> Sample:
        device_s = (k - first) * DT + (stall_s if k - first >= 100 else 0.0)
        return Sample(base + math.radians(30.0) * device_s, sample.pressure_gauge, k, 10.0 + device_s)

    bench.driver.override = rising
    bench.step(300)
    # counted in ticks, the 5.1 deg of the stall would fall into one tick of a 50-tick window: 131 deg/s
    assert bench.state == State.RUNNING, bench.loop.supervisor.reason
    assert bench.loop.supervisor.speed == pytest.approx(math.radians(30.0), rel=1e-6)


def test_a_frozen_sensor_faults_after_the_stated_number_of_stale_reads():
    bench = Bench(Limits(stale_reads=10))
    bench.start()
    bench.driver.frozen = Sample(math.radians(30.0), 2e5, 12345)  # the same sample, counter and all
    bench.step(10)  # the first frozen sample is new; nine stale reads after it are a hiccup ...
    assert bench.state == State.RUNNING
    bench.step(1)
    assert bench.state == State.FAULT  # ... the tenth is a fault
    bench.step(100)
    bench.assert_ended(State.FAULT, "sensor stale", "failed")


def test_late_reads_count_as_stale():
    bench = Bench(Limits(stale_reads=5))
    bench.start()
    bench.driver.read_error = StaleRead("no reply within 0.5 ms")
    bench.step(100)
    bench.assert_ended(State.FAULT, "sensor stale", "failed")


def test_a_hold_command_ends_the_run_with_its_reason():
    bench = Bench()
    bench.start()
    bench.step(commands=[c.Hold("operator presence lost: the panel's connection has been gone for 2.1 s")])
    bench.step(100)
    bench.assert_ended(State.HOLD, "operator presence lost", "stopped")


def test_an_arm_past_its_range_is_recovered_by_a_lowering_from_hold():
    bench = Bench()
    bench.step(20)
    bench.driver.rig.settle(math.radians(110.0), 0.0)  # past the 108 deg limit (a crafted trajectory did it)
    bench.step(100)
    assert bench.state == State.HOLD and "outside" in bench.loop.supervisor.reason
    bench.step(commands=[c.Reset("op")])
    assert not bench.ack().ok and "lower the arm" in (bench.ack().error or "")
    bench.step(commands=[c.Lower(math.radians(10.0), math.radians(5.0), "op")])
    ack = bench.ack()
    assert ack.ok and ack.applied["recovery"] and bench.state == State.LOWERING
    bench.step(5)
    assert bench.state == State.LOWERING  # not re-tripped by the range it is leaving
    for _ in range(40):
        bench.step(1000)
        if bench.state == State.IDLE:
            break
    assert bench.state == State.IDLE
    assert math.degrees(bench.rows[-1][INDEX["theta"]]) == pytest.approx(10.0, abs=2.5)
    angles = np.degrees([r[INDEX["theta"]] for r in bench.rows[-20000:]])
    assert np.max(np.abs(np.diff(angles[::500]))) / 0.5 < 12.0  # about 5 deg/s, never a drop


def test_the_reference_never_moves_faster_than_the_rate_limit():
    from pamcore.trajectory import Segment, Trajectory

    bench = Bench()
    bench.step(20)
    # a trajectory built around the checks: a jump of 40 deg in one tick
    jump = Trajectory([Segment(0.5, 0.5, math.radians(10.0), math.radians(50.0), "step")], [], 3.0)
    bench.step(commands=[c.StartRun(1, jump, "ff+pid", {}, 0.0, "op")])
    bench.step(1500)
    desired = np.array([r[INDEX["theta_d"]] for r in bench.rows if r[INDEX["run_id"]] == 1])
    limit = bench.loop.supervisor.limits.max_rate_rad_s
    assert np.max(np.abs(np.diff(desired))) / DT == pytest.approx(limit, rel=1e-6)


def test_a_lasting_driver_fault_is_reported_once_not_every_tick():
    bench = Bench()
    bench.start()
    bench.driver.read_error = DriverFault("link down")
    bench.step(500)
    trips = [e for e in bench.events("state") if e.data["new"] == "FAULT"]
    assert len(trips) == 1
    infos_after = [e for e in bench.events("driver_info") if e.tick >= trips[0].tick]
    assert len(infos_after) <= 2  # the one at the trip, and at most one of the once-a-second reports


def test_a_link_lost_after_its_stale_trip_is_reported_within_a_second(monkeypatch):
    bench = Bench(Limits(stale_reads=10))
    bench.start()
    link = {"link": "up"}
    monkeypatch.setattr(bench.driver, "info", lambda: {"name": "spy", **link})
    bench.driver.read_error = StaleRead("no reply")  # the device went silent: the socket still looks up
    bench.step(10)
    assert bench.state == State.FAULT
    trip_tick = bench.loop.tick_count
    bench.step(5)
    link["link"] = "down"  # the operating system now says the peer is gone
    bench.driver.read_error = DriverFault("connection reset")
    bench.step(1000)  # the once-a-second report
    shown = [e.data["link"] for e in bench.events("driver_info") if e.tick >= trip_tick - 1]
    assert shown[0] == "up" and shown[-1] == "down" and len(shown) <= 3


def test_the_first_reset_after_a_lost_link_reads_a_fresh_sample():
    # a lost link leaves the last reading NaN; the reset reconnects (clear_fault) and must read the rig again,
    # not refuse on the NaN the loss left behind (it did, every first time)
    bench = Bench()
    bench.start()
    bench.driver.read_error = RigLost("link lost: closed by the device")
    bench.step(50)
    assert bench.state == State.FAULT
    bench.driver.clear_fault = lambda: setattr(bench.driver, "read_error", None)  # type: ignore[method-assign]
    bench.step(commands=[c.Reset("op")])
    ack = bench.ack()
    assert ack.ok, ack.error
    assert bench.state == State.IDLE
    assert math.isfinite(bench.rows[-1][INDEX["theta"]])


def test_a_reset_never_decides_on_a_sample_older_than_a_few_ticks():
    bench = Bench(Limits(stale_reads=1000))  # a silence that has not tripped FAULT yet
    bench.start()
    bench.step(commands=[c.StopRun("op")])
    assert bench.state == State.HOLD
    bench.driver.read_error = StaleRead("no reply within 1 ms")
    bench.step(FRESH_SAMPLE_TICKS)
    bench.step(commands=[c.Reset("op")])  # the last sample is FRESH_SAMPLE_TICKS + 1 ticks old
    ack = bench.ack()
    assert not ack.ok and "no fresh sample" in (ack.error or "")
    assert bench.state == State.HOLD
    bench.driver.read_error = None
    bench.step(commands=[c.Reset("op")])
    assert bench.ack().ok and bench.state == State.IDLE


def test_a_reset_within_a_few_ticks_of_the_last_sample_is_taken():
    bench = Bench(Limits(stale_reads=1000))
    bench.start()
    bench.step(commands=[c.StopRun("op")])
    bench.driver.read_error = StaleRead("no reply within 1 ms")
    bench.step(FRESH_SAMPLE_TICKS - 1)
    bench.step(commands=[c.Reset("op")])  # a hiccup of a tick or two is no reason to refuse
    assert bench.ack().ok and bench.state == State.IDLE


@pytest.mark.parametrize(
    "error, status", [(RigLost("link lost: closed by the device"), "aborted"), (DriverFault("DAQ fault"), "failed")]
)
def test_a_run_the_rig_went_away_from_is_aborted_a_faulting_one_failed(error, status):
    bench = Bench()
    bench.start()
    bench.driver.read_error = error
    bench.step(100)
    bench.assert_ended(State.FAULT, str(error), status)


def test_every_run_end_event_carries_the_drivers_figures_and_its_stale_reads():
    bench = Bench(Limits(stale_reads=100))
    bench.step(20)
    bench.step(commands=[c.StartRun(1, LIFT, "ff+pid", {}, 23.0, "op")])
    real = bench.driver.read
    calls = iter(range(10**6))

    def hiccups(deadline_s: float) -> Sample:
        if next(calls) % 100 == 0:  # one late reply in a hundred
            raise StaleRead("no reply within 0.5 ms")
        return real(deadline_s)

    bench.driver.read = hiccups  # type: ignore[method-assign]
    bench.step(int(LIFT.duration_s / DT) + 5)
    completed = bench.events("run_completed")
    assert [e.run_id for e in completed] == [1]
    figures = completed[0].data
    assert figures["driver"]["name"] == "sim"
    assert figures["during_run"]["stale_reads"] == pytest.approx(LIFT.duration_s / DT / 100, abs=2)
    # a stopped run says the same
    bench.driver.rig.settle(math.radians(10.0), 23.0)
    bench.step(2)
    bench.step(commands=[c.StartRun(2, LIFT, "ff+pid", {}, 23.0, "op")])
    assert bench.ack().ok, bench.ack().error
    bench.step(500)
    bench.step(commands=[c.StopRun("op")])
    ended = bench.events("run_ended")[-1]
    assert ended.run_id == 2 and ended.data["driver"]["name"] == "sim"
    assert ended.data["during_run"]["stale_reads"] == pytest.approx(5, abs=1)


def test_the_telemetry_carries_the_payload_the_rig_says_not_the_typed_one():
    # an emulated rig with nobody in it, a run typed at 23 kg: the record must show 0 kg beside the model's 23
    bench = Bench()
    bench.driver.override = lambda sample, _tick: Sample(
        sample.theta, sample.pressure_gauge, sample.counter, sample.device_time_s, 0.0
    )
    bench.start(payload_kg=23.0, ticks=100)
    row = bench.rows[-1]
    assert row[INDEX["payload_kg"]] == 0.0
    assert row[INDEX["payload_model_kg"]] == 23.0
    bench.driver.override = lambda sample, _tick: Sample(sample.theta, sample.pressure_gauge, sample.counter)
    bench.step(2)  # a rig that cannot weigh: the model's payload, as before
    assert bench.rows[-1][INDEX["payload_kg"]] == 23.0
