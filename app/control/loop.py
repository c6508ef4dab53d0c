"""One control tick: commands -> driver.read -> supervisor -> controller -> supervisor -> driver.write.

Pure with respect to time: the process that runs it passes the clock in, so tests drive it tick by tick.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.control import commands as c
from app.control.drivers import Driver, DriverFault, SimulatorDriver
from app.control.ring import FIELDS, INDEX
from app.control.supervisor import LATCHED, Limits, State, Supervisor
from app.simulation import json_safe
from pamcore.controllers import Controller, Measurement, Reference, make_controller
from pamcore.controllers.gains import GainChanges, with_changes
from pamcore.params import ParameterError
from pamcore.trajectory import Segment, Trajectory

LOWERING_DONE_BAND_RAD = math.radians(2.0)
START_BAND_RAD = math.radians(3.0)  # a run starts only with the arm this close to its first angle
LOWERING_GRACE_S = 5.0


@dataclass
class ActiveReference:
    trajectory: Trajectory
    start_tick: int
    run_id: int | None  # None while lowering

    def sample(self, tick: int, dt: float) -> tuple[float, float, float, bool]:
        t = (tick - self.start_tick) * dt
        pos, vel, acc = self.trajectory.sample(np.array([t]))
        return float(pos[0]), float(vel[0]), float(acc[0]), t >= self.trajectory.duration_s


class ControlLoop:
    def __init__(
        self,
        driver: Driver,
        dt: float,
        emit: Callable[[c.Ack | c.Event], None],
        limits: Limits | None = None,
        controller: str = "ff+fuzzy",
    ) -> None:
        self.driver = driver
        self.dt = dt
        self.emit = emit
        self.supervisor = Supervisor(limits or Limits(tick_s=dt))
        self.controller: Controller = make_controller(controller)
        self.tick_count = 0
        self.seq = 0
        self.reference: ActiveReference | None = None
        self.model_payload_kg = 0.0
        self.shutdown = False
        self._row = np.zeros(len(FIELDS))
        self._last_u = 0.0
        self._last_theta = math.nan
        self._last_pressure = math.nan

    # -- commands -------------------------------------------------------------------------------------
    def handle(self, envelope: c.Envelope, wall: float) -> None:
        cmd = envelope.command
        try:
            applied = self._apply(cmd, wall)
        except _Refused as refusal:
            self.emit(c.Ack(envelope.id, False, self.seq, self.tick_count, refusal.message, refusal.code))
            return
        self.seq += 1
        self.emit(c.Ack(envelope.id, True, self.seq, self.tick_count, applied=applied))

    def _apply(self, cmd: c.Command, wall: float) -> dict[str, Any]:
        handler = _HANDLERS.get(type(cmd))
        if handler is None:
            raise _Refused("invalid", f"unknown command {type(cmd).__name__}")
        return handler(self, cmd, wall)  # type: ignore[operator]

    def _estop(self, cmd: c.EStop, wall: float) -> dict[str, Any]:
        self._end_run("stopped", "e-stop", cmd.actor, wall)
        self._set_state(State.ESTOP, f"e-stop by {cmd.actor}", cmd.actor, wall)
        return self._status()

    def _shutdown(self, cmd: c.Shutdown, wall: float) -> dict[str, Any]:
        self._end_run("stopped", "control process shut down", cmd.actor, wall)
        self.shutdown = True
        return {}

    def _reset(self, cmd: c.Reset, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state not in LATCHED:
            raise _Refused("state", f"nothing to reset in {state.name}")
        reason = self.supervisor.check_reading(self._last_theta, self._last_pressure)
        if reason:
            raise _Refused("state", f"cannot reset: {reason}")
        self._set_state(State.IDLE, f"reset by {cmd.actor}", cmd.actor, wall)
        return self._status()

    def _start_run(self, cmd: c.StartRun, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state != State.IDLE:
            raise _Refused("state", f"a run starts from IDLE, not {state.name}")
        start = cmd.trajectory.start_rad
        if not math.isfinite(self._last_theta) or abs(self._last_theta - start) > START_BAND_RAD:
            raise _Refused(
                "state",
                f"the arm is at {math.degrees(self._last_theta):.1f} deg and the trajectory "
                f"starts at {math.degrees(start):.1f} deg: lower or move it there first",
            )
        controller = self._build(cmd.controller, cmd.gains)
        if isinstance(self.driver, SimulatorDriver):
            self.driver.attach_payload(cmd.payload_kg)
        self.model_payload_kg = cmd.payload_kg
        self.controller = controller
        controller.align(0.0, Reference(start), self._measurement())
        self.reference = ActiveReference(cmd.trajectory, self.tick_count, cmd.run_id)
        self._set_state(State.RUNNING, f"run {cmd.run_id} started", cmd.actor, wall, cmd.run_id)
        self._event("run_started", wall, cmd.actor, self._controller_status(), cmd.run_id)
        return {"run_id": cmd.run_id, "start_tick": self.tick_count, **self._controller_status()}

    def _stop_run(self, cmd: c.StopRun, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state not in (State.RUNNING, State.LOWERING):
            raise _Refused("state", f"nothing to stop in {state.name}")
        self._end_run("stopped", cmd.reason, cmd.actor, wall)
        self._set_state(State.HOLD, f"{cmd.reason} by {cmd.actor}", cmd.actor, wall)
        return self._status()

    def _set_controller(self, cmd: c.SetController, wall: float) -> dict[str, Any]:
        controller = self._build(cmd.controller, cmd.gains)
        old = self._controller_status()
        if self.supervisor.state in (State.RUNNING, State.LOWERING) and self.reference is not None:
            pos, vel, acc, _ = self.reference.sample(self.tick_count, self.dt)
            controller.align(self._last_u, Reference(pos, vel, acc), self._measurement())
        self.controller = controller
        self._event("controller_switched", wall, cmd.actor, {"old": old, "new": self._controller_status()})
        return self._controller_status()

    def _set_gains(self, cmd: c.SetGains, wall: float) -> dict[str, Any]:
        try:
            gains = with_changes(self.controller.gains, cmd.changes)
        except ParameterError as exc:
            raise _Refused("invalid", str(exc)) from None
        old = json_safe(self.controller.describe_gains())
        self.controller.set_gains(gains)
        new = json_safe(self.controller.describe_gains())
        changed = {k: {"old": old[k], "new": new[k]} for k in cmd.changes}
        self._event(
            "gain_change",
            wall,
            cmd.actor,
            {"controller": self.controller.name, "changes": changed, "seq": self.seq + 1},
        )
        return self._controller_status()

    def _lower(self, cmd: c.Lower, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state not in (State.IDLE, State.HOLD, State.RUNNING):
            raise _Refused("state", f"cannot lower from {state.name}")
        if self._last_theta <= cmd.target_rad + LOWERING_DONE_BAND_RAD:
            raise _Refused("state", "the arm is already at or below the lowering target")
        self._end_run("stopped", "lowered", cmd.actor, wall)
        span = (self._last_theta - cmd.target_rad) / cmd.rate_rad_s
        path = Trajectory([Segment(0.0, span, self._last_theta, cmd.target_rad, "linear")], [], span)
        self.controller.align(self._last_u, Reference(self._last_theta), self._measurement())
        self.reference = ActiveReference(path, self.tick_count, None)
        self._set_state(State.LOWERING, f"lowering by {cmd.actor}", cmd.actor, wall)
        return {"target_deg": math.degrees(cmd.target_rad), "duration_s": span}

    def _sim_payload(self, cmd: c.SimPayload, wall: float) -> dict[str, Any]:
        if not isinstance(self.driver, SimulatorDriver):
            raise _Refused("state", "payload changes are for the simulator only")
        old_kg = self.driver.payload_kg
        self.driver.change_payload(cmd.payload_kg, cmd.ramp_s)
        self._event(
            "payload_change", wall, cmd.actor, {"old_kg": old_kg, "new_kg": cmd.payload_kg, "ramp_s": cmd.ramp_s}
        )
        return {"payload_kg": cmd.payload_kg, "ramp_s": cmd.ramp_s}

    def _measurement(self) -> Measurement:
        return Measurement(self._last_theta, self._last_pressure, self.model_payload_kg)

    def _event(self, kind: str, wall: float, actor: str, data: dict[str, Any], run_id: int | None = None) -> None:
        self.emit(c.Event(kind, self.tick_count, wall, actor, run_id if run_id is not None else self._run_id(), data))

    def _build(self, name: str, gains: GainChanges) -> Controller:
        try:
            return make_controller(name, gains)
        except (KeyError, ParameterError) as exc:
            raise _Refused("invalid", str(exc)) from None

    # -- the tick -------------------------------------------------------------------------------------
    def tick(
        self,
        *,
        t: float,
        wall: float,
        heartbeat: float,
        period_error: float,
        exec_time: float,
        overran: bool,
        commands: list[c.Envelope],
        web_alive: bool = True,
    ) -> np.ndarray:
        for envelope in commands:
            self.handle(envelope, wall)
        try:
            sensors = self.driver.read()
        except DriverFault as exc:
            self._fault(str(exc), wall)
            theta = pressure = math.nan
        else:
            theta, pressure = sensors.theta, sensors.pressure_gauge
        self._last_theta, self._last_pressure = theta, pressure
        if self.supervisor.state not in LATCHED:
            reason = self.supervisor.check(theta, pressure, heartbeat, overran, web_alive)
            if reason:
                self._end_run("stopped", reason, "supervisor", wall)
                self._set_state(State.HOLD, reason, "supervisor", wall)

        row = self._row
        row[:] = math.nan
        row[INDEX["u_ff"]] = row[INDEX["u_fb"]] = 0.0
        u = 0.0
        if self.supervisor.state in (State.RUNNING, State.LOWERING) and self.reference is not None:
            pos, vel, acc, finished = self.reference.sample(self.tick_count, self.dt)
            command = self.controller.update(
                t, self.dt, Reference(pos, vel, acc), Measurement(theta, pressure, self.model_payload_kg)
            )
            u = command.u
            row[INDEX["theta_d"]], row[INDEX["omega_d"]] = pos, vel
            row[INDEX["pressure_d"]] = command.pressure_desired_gauge
            row[INDEX["u_ff"]], row[INDEX["u_fb"]] = command.feedforward, command.feedback
            row[INDEX["p_term"]], row[INDEX["i_term"]], row[INDEX["d_term"]] = (
                command.p_term,
                command.i_term,
                command.d_term,
            )
            row[INDEX["run_id"]] = self.reference.run_id or 0
        else:
            finished = False
        u = self.supervisor.limit(u)
        try:
            self.driver.write(u)
        except DriverFault as exc:
            self._fault(str(exc), wall)
        self._last_u = u
        row[INDEX["tick"]] = self.tick_count
        row[INDEX["t"]] = t
        row[INDEX["wall"]] = wall
        row[INDEX["state"]] = int(self.supervisor.state)
        if math.isnan(row[INDEX["run_id"]]):
            row[INDEX["run_id"]] = 0
        row[INDEX["seq"]] = self.seq
        row[INDEX["theta"]] = theta
        row[INDEX["pressure"]] = pressure
        row[INDEX["u"]] = u
        payload = self.driver.payload_kg if isinstance(self.driver, SimulatorDriver) else self.model_payload_kg
        row[INDEX["payload_kg"]] = payload
        row[INDEX["period_error"]] = period_error
        row[INDEX["exec_time"]] = exec_time
        row[INDEX["overrun"]] = 1.0 if overran else 0.0
        if finished:
            self._finish_reference(theta, row[INDEX["theta_d"]], wall)
        self.tick_count += 1
        return row

    def _finish_reference(self, theta: float, target: float, wall: float) -> None:
        ref = self.reference
        assert ref is not None
        if ref.run_id is not None:
            self.emit(c.Event("run_completed", self.tick_count, wall, "control", ref.run_id, {}))
            self.reference = None
            self._set_state(State.IDLE, f"run {ref.run_id} completed", "control", wall)
            return
        late = (self.tick_count - ref.start_tick) * self.dt - ref.trajectory.duration_s
        if abs(theta - target) < LOWERING_DONE_BAND_RAD or late > LOWERING_GRACE_S:
            self.reference = None
            self._set_state(State.IDLE, "lowered", "control", wall)

    def _end_run(self, status: str, reason: str, actor: str, wall: float) -> None:
        if self.reference is not None and self.reference.run_id is not None:
            self.emit(
                c.Event(
                    "run_ended",
                    self.tick_count,
                    wall,
                    actor,
                    self.reference.run_id,
                    {"status": status, "reason": reason},
                )
            )
        self.reference = None

    def _fault(self, reason: str, wall: float) -> None:
        self._end_run("failed", reason, "driver", wall)
        self._set_state(State.FAULT, reason, "driver", wall)

    def _set_state(self, state: State, reason: str, actor: str, wall: float, run_id: int | None = None) -> None:
        old = self.supervisor.state
        if state in LATCHED:
            if not self.supervisor.trip(state, reason):
                return
        else:
            self.supervisor.state = state
            self.supervisor.reason = reason
        if old != state:
            self.emit(
                c.Event(
                    "state",
                    self.tick_count,
                    wall,
                    actor,
                    run_id,
                    {"old": old.name, "new": state.name, "reason": reason},
                )
            )

    def _run_id(self) -> int | None:
        return self.reference.run_id if self.reference is not None else None

    def _controller_status(self) -> dict[str, Any]:
        # an unbounded limit (inf) travels as None: the status goes on to JSON and the database
        return {"controller": self.controller.name, "gains": json_safe(self.controller.describe_gains())}

    def _status(self) -> dict[str, Any]:
        return {"state": self.supervisor.state.name, "reason": self.supervisor.reason}


class _Refused(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


_HANDLERS = {
    c.EStop: ControlLoop._estop,
    c.Shutdown: ControlLoop._shutdown,
    c.Reset: ControlLoop._reset,
    c.StartRun: ControlLoop._start_run,
    c.StopRun: ControlLoop._stop_run,
    c.SetController: ControlLoop._set_controller,
    c.SetGains: ControlLoop._set_gains,
    c.Lower: ControlLoop._lower,
    c.SimPayload: ControlLoop._sim_payload,
}
