"""The control loop tick by tick with the simulator driver and a clock passed in (no processes, no sleeps)."""

import math

import numpy as np
import pytest

from app.control.drivers import DriverFault, Sample
from app.control.drivers.sim import SimulatorDriver
from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.control.shared.safety import State
from pamcore.trajectory import lift_hold_return
from tests.support.loop import DT, LoopHarness

SHORT = lift_hold_return(rest_s=0.5, lift_s=4.0, hold_s=1.0, return_s=4.0, final_rest_s=0.5)


@pytest.fixture
def rig() -> LoopHarness:
    r = LoopHarness(SimulatorDriver(dt=DT, rest_angle_rad=math.radians(10.0), seed=3), wall_offset_s=1000.0)
    r.step(20)
    return r


def test_idle_arm_hangs_at_rest_with_the_valve_closed(rig):
    row = rig.step(500)
    assert rig.state == State.IDLE
    assert row[INDEX["u"]] == 0.0
    assert math.degrees(rig.driver.rig.theta) == pytest.approx(10.0, abs=0.05)


def test_a_run_tracks_completes_and_returns_to_idle(rig):
    ack = rig.send(c.StartRun(7, SHORT, "ff+fuzzy", {}, 23.0, "op"))
    assert ack.ok and ack.applied["run_id"] == 7 and ack.seq == 1
    assert rig.state == State.RUNNING
    rig.step(int(SHORT.duration_s / DT) + 5)
    assert rig.state == State.IDLE
    assert [e.run_id for e in rig.events("run_completed")] == [7]
    run_rows = np.array([r for r in rig.rows if r[INDEX["run_id"]] == 7])
    assert len(run_rows) == int(SHORT.duration_s / DT) + 1
    error = np.degrees(run_rows[:, INDEX["theta_d"]] - run_rows[:, INDEX["theta"]])
    assert np.sqrt(np.mean(error**2)) < 8.0
    assert np.all(np.abs(run_rows[:, INDEX["u"]] - run_rows[:, INDEX["u_ff"]] - run_rows[:, INDEX["u_fb"]]) < 1e-9)


def test_commands_in_the_wrong_state_are_refused_with_a_reason(rig):
    assert rig.send(c.EStop("viewer")).ok
    assert rig.state == State.ESTOP
    ack = rig.send(c.StartRun(1, SHORT, "pid", {}, 0.0, "op"))
    assert not ack.ok and ack.code == "state" and "ESTOP" in ack.error
    assert rig.send(c.Reset("op")).ok
    assert rig.state == State.IDLE
    assert not rig.send(c.Reset("op")).ok


def test_estop_mid_run_ends_the_run_and_closes_the_valve(rig):
    rig.send(c.StartRun(2, SHORT, "ff+pid", {}, 23.0, "op"))
    rig.step(1500)
    rig.send(c.EStop("viewer"))
    row = rig.step(200)
    assert rig.state == State.ESTOP
    assert row[INDEX["u"]] == 0.0 and row[INDEX["run_id"]] == 0
    ended = rig.events("run_ended")
    assert ended[-1].run_id == 2 and ended[-1].data["status"] == "stopped"


@pytest.mark.parametrize(
    "kwargs, reason",
    [
        ({"beating": False, "n": 1100}, "heartbeat"),
        ({"web_alive": False}, "web process gone"),
        ({"overran": True, "n": 30}, "overruns"),
    ],
)
def test_faults_latch_hold_and_keep_the_air_in(rig, kwargs, reason):
    rig.send(c.StartRun(3, SHORT, "ff+fuzzy", {}, 23.0, "op"))
    rig.step(2000)  # mid-lift
    rig.step(**{"n": 10, **kwargs})
    assert rig.state == State.HOLD
    pressure_before = rig.driver.rig.pressure_abs
    rig.step(500)
    assert rig.state == State.HOLD
    assert reason in rig.loop.supervisor.reason
    assert all(r[INDEX["u"]] == 0.0 for r in rig.rows[-500:])
    # the muscles keep their air (only the volume change of the swing moves the pressure)
    assert rig.driver.rig.pressure_abs == pytest.approx(pressure_before, rel=0.1)


@pytest.mark.parametrize(
    "kwargs, flag", [({"beating": False, "n": 1100}, "web_silent"), ({"overran": True, "n": 30}, "loop_late")]
)
def test_at_rest_a_silent_web_process_or_a_late_loop_is_recorded_not_latched(rig, kwargs, flag):
    # IDLE already has the valve at its closed centre: a latched HOLD would only make the operator reset
    rig.step(**kwargs)
    assert rig.state == State.IDLE and rig.rows[-1][INDEX["u"]] == 0.0
    rig.step(5)
    shown = [(e.data[flag], e.data["state"]) for e in rig.events("liveness")]
    assert shown == [(True, "IDLE"), (False, "IDLE")]
    ack = rig.send(c.StartRun(3, SHORT, "ff+pid", {}, 23.0, "op"))
    assert ack.ok and rig.state == State.RUNNING


def test_a_non_finite_sensor_value_holds(rig, monkeypatch):
    count = iter(range(10**6))
    monkeypatch.setattr(rig.driver, "read", lambda _deadline: Sample(math.nan, 2e5, next(count)))
    rig.step(3)
    assert rig.state == State.HOLD and "non-finite" in rig.loop.supervisor.reason


def test_a_driver_fault_goes_to_fault(rig, monkeypatch):
    def broken(_deadline):
        raise DriverFault("DAQ timeout")

    monkeypatch.setattr(rig.driver, "read", broken)
    row = rig.step(3)
    assert rig.state == State.FAULT and row[INDEX["u"]] == 0.0


def test_live_gain_change_is_acknowledged_and_recorded(rig):
    rig.send(c.StartRun(4, SHORT, "ff+pid", {}, 23.0, "op"))
    rig.step(300)
    ack = rig.send(c.SetGains({"k_p": 3.0}, "eng"))
    assert ack.ok and ack.applied["gains"]["k_p"] == 3.0
    event = rig.events("gain_change")[-1]
    assert event.data["changes"] == {"k_p": {"old": 5.0, "new": 3.0}}
    assert event.run_id == 4 and event.actor == "eng"
    bad = rig.send(c.SetGains({"k_p": -1.0}, "eng"))
    assert not bad.ok and bad.code == "invalid"


@pytest.mark.parametrize("controller", ["ff+pid", "ff+fuzzy", "pid"])
def test_a_run_starts_bumplessly_with_the_person_attached(rig, controller):
    # the simulated person is strapped in at the start: the first command matches the closed valve before it,
    # and the arm holds its rest angle through the rest phase (a start aligned to an empty arm's pressure
    # vented 0.39 V and let it sag 2.6 deg)
    rig.send(c.StartRun(4, SHORT, controller, {}, 23.0, "op"))
    first = rig.rows[-1]
    assert first[INDEX["u"]] == pytest.approx(0.0, abs=0.03)
    rig.step(int(0.5 / DT) - 1)
    rest = np.array([r for r in rig.rows if r[INDEX["run_id"]] == 4])
    assert np.max(np.abs(np.degrees(rest[:, INDEX["theta_d"]] - rest[:, INDEX["theta"]]))) < 0.5


def test_controller_switch_mid_run_is_bumpless(rig):
    rig.send(c.StartRun(5, SHORT, "ff+fuzzy", {}, 23.0, "op"))
    rig.step(1800)
    before = rig.rows[-1][INDEX["u"]]
    rig.send(c.SetController("ff+pid", {}, "eng"))
    after = rig.rows[-1][INDEX["u"]]
    assert abs(after - before) < 0.05
    assert rig.loop.controller.name == "ff+pid"


def test_stop_holds_and_lowering_brings_the_arm_down_slowly(rig):
    rig.send(c.StartRun(6, SHORT, "ff+pid", {}, 23.0, "op"))
    rig.step(2500)
    rig.send(c.StopRun("op"))
    assert rig.state == State.HOLD
    rig.step(3000)  # the held arm rings out on its air spring
    high = rig.driver.rig.theta
    ack = rig.send(c.Lower(math.radians(10.0), math.radians(5.0), "op"))
    assert ack.ok and rig.state == State.LOWERING
    angles = []
    for _ in range(40):
        rig.step(500)
        angles.append(rig.driver.rig.theta)
        if rig.state == State.IDLE:
            break
    assert rig.state == State.IDLE
    assert math.degrees(rig.driver.rig.theta) == pytest.approx(10.0, abs=2.5)
    speeds = np.degrees(np.abs(np.diff([high, *angles]))) / 0.5
    assert speeds.max() < 12.0  # about the commanded 5 deg/s, never a drop
    assert all(abs(r[INDEX["u"]]) <= 1.5 for r in rig.rows[-len(angles) * 500 :])


def test_start_far_from_the_trajectory_start_is_refused(rig):
    rig.driver.rig.settle(math.radians(50.0), 0.0)
    rig.step(2)
    ack = rig.send(c.StartRun(8, SHORT, "pid", {}, 0.0, "op"))
    assert not ack.ok and "positioning ramp" in ack.error


def test_simulated_payload_change(rig):
    ack = rig.send(c.SimPayload(27.0, 2.0, "op"))
    assert ack.ok
    rig.step(2500)
    assert rig.rows[-1][INDEX["payload_kg"]] == pytest.approx(27.0)
    assert rig.events("payload_change")[-1].data == {"old_kg": 0.0, "new_kg": 27.0, "ramp_s": 2.0}


def test_what_leaves_the_loop_is_strict_json(rig):
    import json

    rig.send(c.StartRun(9, SHORT, "pid", {}, 11.0, "op"))
    rig.send(c.SetGains({"integral_limit_v": 0.3}, "op"))
    started = rig.events("run_started")[-1]
    assert started.data["gains"]["integral_limit_v"] is None  # unbounded travels as null, not Infinity
    assert rig.events("gain_change")[-1].data["changes"]["integral_limit_v"] == {"old": None, "new": 0.3}
    for message in rig.messages:
        payload = message.data if isinstance(message, c.Event) else message.applied
        json.dumps(payload, allow_nan=False)


def _through(rig: LoopHarness, state: State, limit_s: float = 30.0) -> None:
    for _ in range(int(limit_s / 0.1)):
        rig.step(100)
        if rig.state != state:
            return
    raise AssertionError(f"still {state.name} after {limit_s} s")


@pytest.mark.parametrize(
    ("start_deg", "target_deg", "payload_kg"), [(6.4, 10.0, 23.0), (4.0, 10.0, 40.0), (50.0, 20.0, 0.0)]
)
def test_a_move_brings_the_arm_up_or_down_at_a_limited_rate(start_deg, target_deg, payload_kg):
    # a run on a weaker plant ended at 6.3 deg and /api/lower cannot raise an arm: a move can
    rig = LoopHarness(SimulatorDriver(dt=DT, rest_angle_rad=math.radians(10.0), seed=3), wall_offset_s=1000.0)
    rig.driver.rig.settle(math.radians(start_deg), payload_kg)  # before the first tick: no jump to see
    rig.step(100)
    ack = rig.send(c.Move(math.radians(target_deg), math.radians(5.0), "op"))
    assert ack.ok, ack.error
    assert ack.applied["duration_s"] == pytest.approx(abs(target_deg - start_deg) / 5.0, abs=0.05)
    assert rig.state == State.POSITIONING
    first = len(rig.rows)
    _through(rig, State.POSITIONING)
    assert rig.state == State.IDLE and "moved to" in rig.loop.supervisor.reason
    rows = np.array(rig.rows[first:])
    theta = np.degrees(rows[:, INDEX["theta"]])
    assert theta[-1] == pytest.approx(target_deg, abs=1.0)  # within 0.5 deg, then at rest with the valve closed
    speed = np.abs(np.diff(theta[::500])) / 0.5
    assert speed.max() < 12.0  # about the commanded 5 deg/s (catching up the valve's lag at first), never a jump
    assert np.all(np.abs(rows[:, INDEX["u"]]) <= 1.5 + 1e-12)  # as gentle as a lowering
    assert np.all(rows[:, INDEX["run_id"]] == 0)  # a move is no run
    rig.step(200)
    started = rig.send(c.StartRun(11, SHORT, "ff+pid", {}, payload_kg, "op"))
    assert started.ok or start_deg > target_deg, started.error


def test_a_move_is_refused_outside_idle_and_beyond_the_rate_limit(rig):
    assert not rig.send(c.Move(math.radians(30.0), math.radians(31.0), "op")).ok
    bad = rig.send(c.Move(math.radians(30.0), math.radians(31.0), "op"))
    assert bad.code == "invalid" and "rate" in (bad.error or "")
    assert rig.send(c.Move(math.radians(10.5), math.radians(5.0), "op")).error.startswith("the arm is at")
    rig.send(c.EStop("op"))
    refused = rig.send(c.Move(math.radians(30.0), math.radians(5.0), "op"))
    assert not refused.ok and refused.code == "state" and "ESTOP" in refused.error


def test_a_run_starts_from_where_the_arm_is_with_a_positioning_ramp():
    rig = LoopHarness(SimulatorDriver(dt=DT, rest_angle_rad=math.radians(10.0), seed=3), wall_offset_s=1000.0)
    rig.driver.rig.settle(math.radians(30.0), 0.0)
    rig.step(100)
    ack = rig.send(c.StartRun(12, SHORT, "ff+pid", {}, 23.0, "op", position_rate_rad_s=math.radians(5.0)))
    assert ack.ok, ack.error
    assert ack.applied["positioning"]["from_deg"] == pytest.approx(30.0, abs=0.5)
    assert ack.applied["positioning"]["to_deg"] == pytest.approx(10.0)
    assert rig.state == State.POSITIONING and not rig.events("run_started")
    _through(rig, State.POSITIONING)
    assert rig.state == State.RUNNING
    started = rig.events("run_started")
    assert [e.run_id for e in started] == [12]
    rig.step(int(SHORT.duration_s / DT) + 5)
    assert rig.state == State.IDLE and [e.run_id for e in rig.events("run_completed")] == [12]
    run_rows = np.array([r for r in rig.rows if r[INDEX["run_id"]] == 12])
    assert len(run_rows) == int(SHORT.duration_s / DT) + 1  # the run's record is the trajectory, not the ramp
    assert run_rows[0][INDEX["tick"]] == started[0].tick
    assert math.degrees(run_rows[0][INDEX["theta"]]) == pytest.approx(10.0, abs=2.0)
    error = np.degrees(run_rows[:, INDEX["theta_d"]] - run_rows[:, INDEX["theta"]])
    assert np.sqrt(np.mean(error**2)) < 8.0


def test_a_stop_while_positioning_ends_the_run_before_its_start():
    rig = LoopHarness(SimulatorDriver(dt=DT, rest_angle_rad=math.radians(10.0), seed=3), wall_offset_s=1000.0)
    rig.driver.rig.settle(math.radians(30.0), 0.0)
    rig.step(100)
    assert rig.send(c.StartRun(13, SHORT, "ff+pid", {}, 0.0, "op", position_rate_rad_s=math.radians(5.0))).ok
    rig.step(500)
    assert rig.send(c.StopRun("op")).ok
    assert rig.state == State.HOLD
    ended = rig.events("run_ended")
    assert [e.run_id for e in ended] == [13] and ended[0].data["status"] == "stopped"
    assert "positioning" in ended[0].data["reason"]
    rig.step(500)
    assert not rig.events("run_started")
