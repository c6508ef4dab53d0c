"""The operator's commands, applied at the start of a tick: each handler applies one or refuses it
(Refused: its Ack says why), and every change of state it makes is recorded (state.py)."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from app.control.drivers import DriverFault
from app.control.proc.adaptive import Adaptive
from app.control.proc.reference import (
    LOWERING_DONE_BAND_RAD,
    MOVE_DONE_BAND_RAD,
    START_BAND_RAD,
    ActiveReference,
    Purpose,
)
from app.control.proc.sensing import Sensing
from app.control.proc.state import Refused, describe
from app.control.proc.supervisor import RECOVERY_MARGIN_RAD
from app.control.shared import commands as c
from app.control.shared.commands import RefusalCode
from app.control.shared.safety import LATCHED, MOVING, State
from app.json_safe import json_safe
from pamcore.controllers import Controller, Reference, make_controller
from pamcore.controllers.gains import GainChanges, with_changes
from pamcore.motion import MotionLimits, check_motion
from pamcore.params import ParameterError
from pamcore.trajectory import Segment, Trajectory


class CommandHandlers(Sensing):
    def handle(self, envelope: c.Envelope, wall: float) -> None:
        cmd = envelope.command
        try:
            applied = self._apply(cmd, wall)
        except Refused as refusal:
            self.emit(c.Ack(envelope.id, False, self.seq, self.tick_count, refusal.message, refusal.code))
            return
        except Exception as exc:
            # answered, then the tick's own handler latches FAULT with the safe output
            self.emit(c.Ack(envelope.id, False, self.seq, self.tick_count, describe(exc), RefusalCode.ERROR))
            raise
        self.seq += 1
        self.emit(c.Ack(envelope.id, True, self.seq, self.tick_count, applied=applied))

    def _apply(self, cmd: c.Command, wall: float) -> dict[str, Any]:
        handler = _HANDLERS.get(type(cmd))
        if handler is None:
            raise Refused(RefusalCode.INVALID, f"unknown command {type(cmd).__name__}")
        return handler(self, cmd, wall)

    def _estop(self, cmd: c.EStop, wall: float) -> dict[str, Any]:
        self._end_run("stopped", "e-stop", cmd.actor, wall)
        self._set_state(State.ESTOP, f"e-stop by {cmd.actor}", cmd.actor, wall)
        return self._status()

    def _hold(self, cmd: c.Hold, wall: float) -> dict[str, Any]:
        if self.supervisor.state not in MOVING:
            raise Refused(RefusalCode.STATE, f"nothing to hold in {self.supervisor.state.name}")
        self._end_run("stopped", cmd.reason, cmd.actor, wall)
        self._set_state(State.HOLD, cmd.reason, cmd.actor, wall)
        return self._status()

    def _shutdown(self, cmd: c.Shutdown, wall: float) -> dict[str, Any]:
        self._end_run("stopped", "control process shut down", cmd.actor, wall)
        self.shutdown = True
        return {}

    def _reset(self, cmd: c.Reset, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state not in LATCHED:
            raise Refused(RefusalCode.STATE, f"nothing to reset in {state.name}")
        if state == State.FAULT:
            try:
                self.driver.clear_fault()
            except DriverFault as exc:
                raise Refused(RefusalCode.STATE, f"cannot reset: the rig's fault remains: {exc}") from None
        theta, pressure = self._fresh_reading(wall, "reset")
        reason = self.supervisor.check_reading(theta, pressure)
        if reason:
            raise Refused(RefusalCode.STATE, f"cannot reset: {reason}; lower the arm into range first")
        self._set_state(State.IDLE, f"reset by {cmd.actor}", cmd.actor, wall)
        if state == State.FAULT:
            self._event(c.EventKind.DRIVER_INFO, wall, "control", self._driver_info())  # the link as the reset left it
        return self._status()

    def _start_run(self, cmd: c.StartRun, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state != State.IDLE:
            raise Refused(RefusalCode.STATE, f"a run starts from IDLE, not {state.name}")
        start = cmd.trajectory.start_rad
        theta, _ = self._fresh_reading(wall, "start a run")
        if not math.isfinite(theta):
            raise Refused(RefusalCode.STATE, "cannot start a run: the angle reading is not finite")
        away = abs(theta - start) > START_BAND_RAD
        if away and cmd.position_rate_rad_s is None:
            raise Refused(
                RefusalCode.STATE,
                f"the arm is at {math.degrees(theta):.1f} deg and the trajectory "
                f"starts at {math.degrees(start):.1f} deg: move it there first, or start with a positioning ramp",
            )
        path = self._ramp(theta, start, cmd.position_rate_rad_s) if away and cmd.position_rate_rad_s else None
        controller = self._build(cmd.controller, cmd.gains)
        adaptive = Adaptive.for_run(
            controller.model,
            cmd.payload_kg,
            feed=cmd.feed_estimate,
            schedule=cmd.schedule,
            params=self.estimator_params,
        )
        scheduled = adaptive.initial_gains(cmd.payload_kg)
        if scheduled is not None:
            controller.set_gains(scheduled)
        if self._payload_driver is not None:
            self._payload_driver.attach_payload(cmd.payload_kg)
            # the muscles now hold the person: align to that pressure, not to the last tick's (an empty arm's),
            # or the integral starts off by the difference and the arm sags through the rest phase
            self._read(wall, again=True)
        self.model_payload_kg = self.typed_payload_kg = cmd.payload_kg
        self.adaptive = adaptive
        self.controller = controller
        if path is not None:
            # the run waits outside the record until the ramp has brought the arm to its start (_finish_reference)
            controller.align(self._last_u, Reference(theta), self._measurement())
            self.reference = ActiveReference(path, self.tick_count, None, Purpose.POSITION)
            self._pending_start = cmd
            self._run_stale_reads = 0  # a run that ends before its start reports its positioning's figures
            self._run_driver = self._driver_info()
            rate_deg_s = math.degrees(cmd.position_rate_rad_s or 0.0)
            self._set_state(
                State.POSITIONING,
                f"positioning for run {cmd.run_id}: {math.degrees(theta):.1f} -> {math.degrees(start):.1f} deg "
                f"at {rate_deg_s:.1f} deg/s, by {cmd.actor}",
                cmd.actor,
                wall,
            )
            positioning = {
                "from_deg": math.degrees(theta),
                "to_deg": math.degrees(start),
                "duration_s": path.duration_s,
            }
            return {"run_id": cmd.run_id, "positioning": positioning, **self._controller_status()}
        return self._begin_run(cmd, wall)

    def _begin_run(self, cmd: c.StartRun, wall: float) -> dict[str, Any]:
        start = cmd.trajectory.start_rad
        self.controller.align(self._last_u, Reference(start), self._measurement())
        self.reference = ActiveReference(cmd.trajectory, self.tick_count, cmd.run_id)
        self._set_state(State.RUNNING, f"run {cmd.run_id} started", cmd.actor, wall, cmd.run_id)
        self._run_stale_reads = 0
        self._run_driver = self._driver_info()
        self._event(
            c.EventKind.RUN_STARTED,
            wall,
            cmd.actor,
            {**self._controller_status(), "driver": self._run_driver},
            cmd.run_id,
        )
        return {"run_id": cmd.run_id, "start_tick": self.tick_count, **self._controller_status()}

    def _stop_run(self, cmd: c.StopRun, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state not in MOVING:
            raise Refused(RefusalCode.STATE, f"nothing to stop in {state.name}")
        self._end_run("stopped", cmd.reason, cmd.actor, wall)
        self._set_state(State.HOLD, f"{cmd.reason} by {cmd.actor}", cmd.actor, wall)
        return self._status()

    def _set_controller(self, cmd: c.SetController, wall: float) -> dict[str, Any]:
        controller = self._build(cmd.controller, cmd.gains)
        old = self._controller_status()
        if self.supervisor.state in MOVING and self.reference is not None:
            pos, vel, acc, _ = self.reference.sample(self.tick_count, self.dt)
            controller.align(self._last_u, Reference(pos, vel, acc), self._measurement())
        self.controller = controller
        self._event(c.EventKind.CONTROLLER_SWITCHED, wall, cmd.actor, {"old": old, "new": self._controller_status()})
        return self._controller_status()

    def _set_gains(self, cmd: c.SetGains, wall: float) -> dict[str, Any]:
        try:
            gains = with_changes(self.controller.gains, cmd.changes)
        except ParameterError as exc:
            raise Refused(RefusalCode.INVALID, str(exc)) from None
        old = json_safe(self.controller.describe_gains())
        self.controller.set_gains(gains)
        new = json_safe(self.controller.describe_gains())
        changed = {k: {"old": old[k], "new": new[k]} for k in cmd.changes}
        self._event(
            c.EventKind.GAIN_CHANGE,
            wall,
            cmd.actor,
            {"controller": self.controller.name, "changes": changed, "seq": self.seq + 1},
        )
        return self._controller_status()

    def _lower(self, cmd: c.Lower, wall: float) -> dict[str, Any]:
        """Bring the arm down at a limited rate, also from HOLD with the arm out of range (recovery)."""
        state = self.supervisor.state
        if state not in (State.IDLE, State.HOLD, State.RUNNING):
            raise Refused(RefusalCode.STATE, f"cannot lower from {state.name}: reset first")
        theta, pressure = self._fresh_reading(wall, "lower")
        if not (math.isfinite(theta) and math.isfinite(pressure)):
            raise Refused(RefusalCode.STATE, "cannot lower: the sensor readings are not finite")
        if not (math.isfinite(cmd.target_rad) and math.isfinite(cmd.rate_rad_s) and cmd.rate_rad_s > 0):
            raise Refused(RefusalCode.INVALID, "lowering target and rate must be finite, the rate positive")
        if cmd.rate_rad_s > self.supervisor.limits.max_rate_rad_s:
            raise Refused(RefusalCode.INVALID, "lowering rate over the rig's rate limit")
        if theta <= cmd.target_rad + LOWERING_DONE_BAND_RAD:
            raise Refused(RefusalCode.STATE, "the arm is already at or below the lowering target")
        ceiling = theta + RECOVERY_MARGIN_RAD
        sensor_fault = self.supervisor.check_reading(theta, pressure, ceiling)
        if sensor_fault:
            raise Refused(RefusalCode.STATE, f"cannot lower: {sensor_fault}")
        out_of_range = self.supervisor.check_reading(theta, pressure) is not None
        self._end_run("stopped", "lowered", cmd.actor, wall)
        span = (theta - cmd.target_rad) / cmd.rate_rad_s
        path = Trajectory([Segment(0.0, span, theta, cmd.target_rad, "linear")], [], span)
        self.controller.align(self._last_u, Reference(theta), self._measurement())
        self.reference = ActiveReference(path, self.tick_count, None, Purpose.LOWER)
        why = "recovery lowering of an arm out of range" if out_of_range else "lowering"
        self._set_state(State.LOWERING, f"{why} by {cmd.actor}", cmd.actor, wall)
        if out_of_range:
            self.supervisor.recovery_ceiling_rad = ceiling
        return {"target_deg": math.degrees(cmd.target_rad), "duration_s": span, "recovery": out_of_range}

    def _move(self, cmd: c.Move, wall: float) -> dict[str, Any]:
        """Bring the arm from IDLE to an angle, up or down, at a limited rate (a lowering can only go down)."""
        state = self.supervisor.state
        if state != State.IDLE:
            raise Refused(RefusalCode.STATE, f"a move starts from IDLE, not {state.name}")
        if not math.isfinite(cmd.target_rad):
            raise Refused(RefusalCode.INVALID, "the move's target must be a finite angle")
        lim = self.supervisor.limits
        if not math.radians(lim.angle_min_deg) <= cmd.target_rad <= math.radians(lim.angle_max_deg):
            raise Refused(RefusalCode.INVALID, f"{math.degrees(cmd.target_rad):.1f} deg is outside the rig's range")
        theta, pressure = self._fresh_reading(wall, "move")
        reason = self.supervisor.check_reading(theta, pressure)
        if reason:
            raise Refused(RefusalCode.STATE, f"cannot move: {reason}")
        if abs(theta - cmd.target_rad) <= MOVE_DONE_BAND_RAD:
            raise Refused(RefusalCode.STATE, f"the arm is at {math.degrees(theta):.1f} deg already")
        path = self._ramp(theta, cmd.target_rad, cmd.rate_rad_s)
        # the model carries what the rig says is on the arm, where it says (else the last run's payload)
        self.model_payload_kg = self._payload_kg()
        # a move is tracked by feedforward + PID at its defaults, whatever the active controller: its integral
        # takes the arm to the angle asked for (feedforward alone, or fuzzy, stop a degree or two short)
        self._mover = make_controller("ff+pid")
        self._mover.align(self._last_u, Reference(theta), self._measurement())
        self._settled_ticks = 0
        self.reference = ActiveReference(path, self.tick_count, None, Purpose.MOVE)
        rate_deg_s = math.degrees(cmd.rate_rad_s)
        self._set_state(
            State.POSITIONING,
            f"moving {math.degrees(theta):.1f} -> {math.degrees(cmd.target_rad):.1f} deg at {rate_deg_s:.1f} deg/s "
            f"by {cmd.actor}",
            cmd.actor,
            wall,
        )
        return {
            "from_deg": math.degrees(theta),
            "target_deg": math.degrees(cmd.target_rad),
            "duration_s": path.duration_s,
        }

    def _ramp(self, from_rad: float, to_rad: float, rate_rad_s: float) -> Trajectory:
        """A linear ramp at a rate the rig allows, checked as every trajectory is (pamcore.motion)."""
        lim = self.supervisor.limits
        if not (math.isfinite(rate_rad_s) and 0 < rate_rad_s <= lim.max_rate_rad_s):
            raise Refused(
                RefusalCode.INVALID,
                f"the rate must be above 0 and at most {math.degrees(lim.max_rate_rad_s):.0f} deg/s",
            )
        motion = MotionLimits(max_rate_rad_s=lim.max_rate_rad_s)
        span = max(abs(to_rad - from_rad) / rate_rad_s, motion.min_segment_s)
        path = Trajectory([Segment(0.0, span, from_rad, to_rad, "linear")], [], span)
        try:
            # one linear segment: its closed form is the check that matters; sampled coarser than the tick so a
            # slow ramp (up to 15 min at 0.1 deg/s) does not cost the tick a million samples
            check_motion(path, motion, max(self.dt, span / 2000))
        except ParameterError as exc:
            raise Refused(RefusalCode.INVALID, str(exc)) from None
        return path

    def _sim_payload(self, cmd: c.SimPayload, wall: float) -> dict[str, Any]:
        if self._payload_driver is None:
            raise Refused(RefusalCode.STATE, "payload changes are for a simulated rig only")
        old_kg = self._payload_driver.payload_kg
        self._payload_driver.change_payload(cmd.payload_kg, cmd.ramp_s)
        self._event(
            c.EventKind.PAYLOAD_CHANGE,
            wall,
            cmd.actor,
            {"old_kg": old_kg, "new_kg": cmd.payload_kg, "ramp_s": cmd.ramp_s},
        )
        return {"payload_kg": cmd.payload_kg, "ramp_s": cmd.ramp_s}

    def _build(self, name: str, gains: GainChanges) -> Controller:
        try:
            return make_controller(name, gains)
        except (KeyError, ParameterError) as exc:
            raise Refused(RefusalCode.INVALID, str(exc)) from None


Handler = Callable[[CommandHandlers, Any, float], dict[str, Any]]
_HANDLERS: dict[type, Handler] = {
    c.EStop: CommandHandlers._estop,
    c.Hold: CommandHandlers._hold,
    c.Shutdown: CommandHandlers._shutdown,
    c.Reset: CommandHandlers._reset,
    c.StartRun: CommandHandlers._start_run,
    c.StopRun: CommandHandlers._stop_run,
    c.SetController: CommandHandlers._set_controller,
    c.SetGains: CommandHandlers._set_gains,
    c.Lower: CommandHandlers._lower,
    c.Move: CommandHandlers._move,
    c.SimPayload: CommandHandlers._sim_payload,
}
