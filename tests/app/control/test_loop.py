"""The control loop tick by tick with the simulator driver and a clock passed in (no processes, no sleeps)."""

import math

import numpy as np
import pytest

from app.control import commands as c
from app.control.drivers import DriverFault, Sample
from app.control.drivers.sim import SimulatorDriver
from app.control.loop import ControlLoop
from app.control.ring import INDEX
from app.control.supervisor import State
from pamcore.trajectory import lift_hold_return

DT = 1e-3
SHORT = lift_hold_return(rest_s=0.5, lift_s=4.0, hold_s=1.0, return_s=4.0, final_rest_s=0.5)


class Rig:
    def __init__(self) -> None:
        self.driver = SimulatorDriver(dt=DT, rest_angle_rad=math.radians(10.0), seed=3)
        self.messages: list[c.Ack | c.Event] = []
        self.loop = ControlLoop(self.driver, DT, self.messages.append)
        self.ids = 0
        self.rows: list[np.ndarray] = []

    def step(
        self,
        n: int = 1,
        *,
        beating: bool = True,
        overran: bool = False,
        web_alive: bool = True,
        commands: list[c.Command] | None = None,
    ) -> np.ndarray:
        envelopes = []
        for cmd in commands or []:
            self.ids += 1
            envelopes.append(c.Envelope(self.ids, cmd))
        for _ in range(n):
            t = self.loop.tick_count * DT
            row = self.loop.tick(
                t=t,
                wall=1000.0 + t,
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
        self.step(commands=[cmd])
        return [m for m in self.messages if isinstance(m, c.Ack)][-1]

    def events(self, kind: str) -> list[c.Event]:
        return [m for m in self.messages if isinstance(m, c.Event) and m.kind == kind]

    @property
    def state(self) -> State:
        return self.loop.supervisor.state


@pytest.fixture
def rig() -> Rig:
    r = Rig()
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
    assert not ack.ok and "lower" in ack.error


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
