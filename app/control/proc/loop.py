"""One control tick: commands -> driver.read -> supervisor -> controller -> supervisor -> driver.write.

Pure with respect to time: the process that runs it passes the clock in, so tests drive it tick by tick.

Every way out of a tick leaves the valve at a supervised output: an exception anywhere in the tick
writes the driver's safe output at once and latches FAULT with the exception's text. Every change of
state, whatever asks for it (a command, the supervisor, an exception), goes through _set_state, which
records it as an event.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from app.control.drivers import Driver, DriverFault, PayloadDriver, RigLost, Sample, StaleRead, check_rate
from app.control.proc.adaptive import Adaptive, rig_estimator_params
from app.control.proc.supervisor import RECOVERY_MARGIN_RAD, Supervisor
from app.control.shared import commands as c
from app.control.shared.ring import FIELDS, INDEX
from app.control.shared.safety import LATCHED, MOVING, Limits, State, Trip
from app.json_safe import json_safe
from pamcore.controllers import Controller, Measurement, Reference, make_controller
from pamcore.controllers.gains import GainChanges, with_changes
from pamcore.motion import MotionLimits, check_motion
from pamcore.params import ParameterError
from pamcore.plant import nominal_model
from pamcore.trajectory import Segment, Trajectory

log = logging.getLogger("pamlab.control")

LOWERING_DONE_BAND_RAD = math.radians(2.0)
# a move ends closer: IDLE then closes the valve where the arm is, and the operator asked for that angle
MOVE_DONE_BAND_RAD = math.radians(0.5)
MOVE_SETTLE_S = 0.5  # ... and stays there this long: a valve closed on a rising arm lets it rise on (3 deg seen)
START_BAND_RAD = math.radians(3.0)  # a run starts only with the arm this close to its first angle
LOWERING_GRACE_S = 5.0
READ_DEADLINE_FRACTION = 0.5  # of the period: a read later than this is stale
DRIVER_INFO_PERIOD_S = 1.0  # how often the driver's link figures (round trip, stale reads) go out
# a command that decides on where the arm is (reset, start, lower) takes this tick's sample, or one at most
# this many ticks old: never the last value before a lost link (NaN) or a silence (seconds old)
FRESH_SAMPLE_TICKS = 3


@dataclass
class ActiveReference:
    trajectory: Trajectory
    start_tick: int
    run_id: int | None  # None while lowering or moving
    purpose: str = "run"  # run, lower, move, or position (the ramp to a run's start)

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
        *,
        first_tick: int = 0,
        first_seq: int = 0,
        initial: Trip | None = None,
    ) -> None:
        # the loop decides on what the driver declares, never on its class or name
        self.capabilities = driver.capabilities
        check_rate(driver.name, 1.0 / dt, self.capabilities)
        self.driver = driver
        self.dt = dt
        self._emit = emit
        self.supervisor = Supervisor(limits or Limits(tick_s=dt))
        self.controller: Controller = make_controller(controller)
        self.tick_count = first_tick
        self.seq = first_seq
        self.reference: ActiveReference | None = None
        self.model_payload_kg = 0.0
        self.typed_payload_kg = 0.0
        # the payload estimate runs whatever the state (its figures are recorded); a run may feed it to the
        # model and to a gain schedule
        # calibrated for this rig: the model alone reads 45 kg as 47.5 on paper-sim (pamcore.payload_estimate)
        self.estimator_params = rig_estimator_params(self.capabilities)
        self.adaptive = Adaptive.for_run(nominal_model(), 0.0, params=self.estimator_params)
        self.shutdown = False
        self._payload_driver = cast(PayloadDriver, driver) if self.capabilities.simulated_payload else None
        self._row = np.zeros(len(FIELDS))
        self._last_u = 0.0
        self._last_theta = math.nan
        self._last_pressure = math.nan
        self._last_sample: Sample | None = None
        self._fresh_tick: int | None = None  # the tick of the last fresh sample
        self._read_tick: int | None = None  # the tick the driver was last read in, and what it gave
        self._tick_reading = (math.nan, math.nan)
        self._run_stale_reads = 0  # stale ticks since the run started, for its end event
        self._run_driver: dict[str, Any] = {}  # the driver's figures at the run's start
        self._pending_start: c.StartRun | None = None  # a run waiting for its positioning ramp
        self._start_due = False  # the positioning ramp has brought the arm to the run's start
        self._mover: Controller | None = None  # what tracks an operator's move (not the active controller)
        self._settled_ticks = 0  # ticks the moved arm has been at its target, after the ramp
        self._liveness = (False, False)  # (web process silent, loop late), as last recorded
        self._read_deadline_s = READ_DEADLINE_FRACTION * dt
        if initial is not None:
            self._set_state(initial.state, initial.reason, "control", 0.0)

    def emit(self, message: c.Ack | c.Event) -> None:
        # a message that cannot leave must not take the tick (and the valve) with it
        try:
            self._emit(message)
        except Exception:
            log.exception("could not send %s", type(message).__name__)

    # -- commands -------------------------------------------------------------------------------------
    def handle(self, envelope: c.Envelope, wall: float) -> None:
        cmd = envelope.command
        try:
            applied = self._apply(cmd, wall)
        except _Refused as refusal:
            self.emit(c.Ack(envelope.id, False, self.seq, self.tick_count, refusal.message, refusal.code))
            return
        except Exception as exc:
            # answered, then the tick's own handler latches FAULT with the safe output
            self.emit(c.Ack(envelope.id, False, self.seq, self.tick_count, _describe(exc), "error"))
            raise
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

    def _hold(self, cmd: c.Hold, wall: float) -> dict[str, Any]:
        if self.supervisor.state not in MOVING:
            raise _Refused("state", f"nothing to hold in {self.supervisor.state.name}")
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
            raise _Refused("state", f"nothing to reset in {state.name}")
        if state == State.FAULT:
            try:
                self.driver.clear_fault()
            except DriverFault as exc:
                raise _Refused("state", f"cannot reset: the rig's fault remains: {exc}") from None
        theta, pressure = self._fresh_reading(wall, "reset")
        reason = self.supervisor.check_reading(theta, pressure)
        if reason:
            raise _Refused("state", f"cannot reset: {reason}; lower the arm into range first")
        self._set_state(State.IDLE, f"reset by {cmd.actor}", cmd.actor, wall)
        if state == State.FAULT:
            self._event("driver_info", wall, "control", self._driver_info())  # the link as the reset left it
        return self._status()

    def _start_run(self, cmd: c.StartRun, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state != State.IDLE:
            raise _Refused("state", f"a run starts from IDLE, not {state.name}")
        start = cmd.trajectory.start_rad
        theta, _ = self._fresh_reading(wall, "start a run")
        if not math.isfinite(theta):
            raise _Refused("state", "cannot start a run: the angle reading is not finite")
        away = abs(theta - start) > START_BAND_RAD
        if away and cmd.position_rate_rad_s is None:
            raise _Refused(
                "state",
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
            self.reference = ActiveReference(path, self.tick_count, None, "position")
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
            "run_started", wall, cmd.actor, {**self._controller_status(), "driver": self._run_driver}, cmd.run_id
        )
        return {"run_id": cmd.run_id, "start_tick": self.tick_count, **self._controller_status()}

    def _stop_run(self, cmd: c.StopRun, wall: float) -> dict[str, Any]:
        state = self.supervisor.state
        if state not in MOVING:
            raise _Refused("state", f"nothing to stop in {state.name}")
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
        """Bring the arm down at a limited rate, also from HOLD with the arm out of range (recovery)."""
        state = self.supervisor.state
        if state not in (State.IDLE, State.HOLD, State.RUNNING):
            raise _Refused("state", f"cannot lower from {state.name}: reset first")
        theta, pressure = self._fresh_reading(wall, "lower")
        if not (math.isfinite(theta) and math.isfinite(pressure)):
            raise _Refused("state", "cannot lower: the sensor readings are not finite")
        if not (math.isfinite(cmd.target_rad) and math.isfinite(cmd.rate_rad_s) and cmd.rate_rad_s > 0):
            raise _Refused("invalid", "lowering target and rate must be finite, the rate positive")
        if cmd.rate_rad_s > self.supervisor.limits.max_rate_rad_s:
            raise _Refused("invalid", "lowering rate over the rig's rate limit")
        if theta <= cmd.target_rad + LOWERING_DONE_BAND_RAD:
            raise _Refused("state", "the arm is already at or below the lowering target")
        ceiling = theta + RECOVERY_MARGIN_RAD
        sensor_fault = self.supervisor.check_reading(theta, pressure, ceiling)
        if sensor_fault:
            raise _Refused("state", f"cannot lower: {sensor_fault}")
        out_of_range = self.supervisor.check_reading(theta, pressure) is not None
        self._end_run("stopped", "lowered", cmd.actor, wall)
        span = (theta - cmd.target_rad) / cmd.rate_rad_s
        path = Trajectory([Segment(0.0, span, theta, cmd.target_rad, "linear")], [], span)
        self.controller.align(self._last_u, Reference(theta), self._measurement())
        self.reference = ActiveReference(path, self.tick_count, None, "lower")
        why = "recovery lowering of an arm out of range" if out_of_range else "lowering"
        self._set_state(State.LOWERING, f"{why} by {cmd.actor}", cmd.actor, wall)
        if out_of_range:
            self.supervisor.recovery_ceiling_rad = ceiling
        return {"target_deg": math.degrees(cmd.target_rad), "duration_s": span, "recovery": out_of_range}

    def _move(self, cmd: c.Move, wall: float) -> dict[str, Any]:
        """Bring the arm from IDLE to an angle, up or down, at a limited rate (a lowering can only go down)."""
        state = self.supervisor.state
        if state != State.IDLE:
            raise _Refused("state", f"a move starts from IDLE, not {state.name}")
        if not math.isfinite(cmd.target_rad):
            raise _Refused("invalid", "the move's target must be a finite angle")
        lim = self.supervisor.limits
        if not math.radians(lim.angle_min_deg) <= cmd.target_rad <= math.radians(lim.angle_max_deg):
            raise _Refused("invalid", f"{math.degrees(cmd.target_rad):.1f} deg is outside the rig's range")
        theta, pressure = self._fresh_reading(wall, "move")
        reason = self.supervisor.check_reading(theta, pressure)
        if reason:
            raise _Refused("state", f"cannot move: {reason}")
        if abs(theta - cmd.target_rad) <= MOVE_DONE_BAND_RAD:
            raise _Refused("state", f"the arm is at {math.degrees(theta):.1f} deg already")
        path = self._ramp(theta, cmd.target_rad, cmd.rate_rad_s)
        # the model carries what the rig says is on the arm, where it says (else the last run's payload)
        self.model_payload_kg = self._payload_kg()
        # a move is tracked by feedforward + PID at its defaults, whatever the active controller: its integral
        # takes the arm to the angle asked for (feedforward alone, or fuzzy, stop a degree or two short)
        self._mover = make_controller("ff+pid")
        self._mover.align(self._last_u, Reference(theta), self._measurement())
        self._settled_ticks = 0
        self.reference = ActiveReference(path, self.tick_count, None, "move")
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
            raise _Refused(
                "invalid", f"the rate must be above 0 and at most {math.degrees(lim.max_rate_rad_s):.0f} deg/s"
            )
        motion = MotionLimits(max_rate_rad_s=lim.max_rate_rad_s)
        span = max(abs(to_rad - from_rad) / rate_rad_s, motion.min_segment_s)
        path = Trajectory([Segment(0.0, span, from_rad, to_rad, "linear")], [], span)
        try:
            # one linear segment: its closed form is the check that matters; sampled coarser than the tick so a
            # slow ramp (up to 15 min at 0.1 deg/s) does not cost the tick a million samples
            check_motion(path, motion, max(self.dt, span / 2000))
        except ParameterError as exc:
            raise _Refused("invalid", str(exc)) from None
        return path

    def _sim_payload(self, cmd: c.SimPayload, wall: float) -> dict[str, Any]:
        if self._payload_driver is None:
            raise _Refused("state", "payload changes are for a simulated rig only")
        old_kg = self._payload_driver.payload_kg
        self._payload_driver.change_payload(cmd.payload_kg, cmd.ramp_s)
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
        try:
            self._tick(t, wall, heartbeat, commands, web_alive, overran)
        except Exception as exc:
            self._fail(exc, wall)
        row = self._row
        row[INDEX["tick"]] = self.tick_count
        row[INDEX["t"]] = t
        row[INDEX["wall"]] = wall
        row[INDEX["state"]] = int(self.supervisor.state)
        row[INDEX["seq"]] = self.seq
        row[INDEX["period_error"]] = period_error
        row[INDEX["exec_time"]] = exec_time
        row[INDEX["overrun"]] = 1.0 if overran else 0.0
        self.tick_count += 1
        return row

    def _tick(
        self, t: float, wall: float, heartbeat: float, commands: list[c.Envelope], web_alive: bool, overran: bool
    ) -> None:
        row = self._row
        row[:] = math.nan
        row[INDEX["u_ff"]] = row[INDEX["u_fb"]] = 0.0
        row[INDEX["run_id"]] = 0
        row[INDEX["u"]] = self.driver.safe_output_v
        for envelope in commands:
            try:
                self.handle(envelope, wall)
            except Exception as exc:
                self._fail(exc, wall)  # the other commands of this tick are still answered
        if self._start_due:
            self._start_due = False
            pending, self._pending_start = self._pending_start, None
            if pending is not None and self.supervisor.state == State.POSITIONING:
                self._read(wall)
                self._begin_run(pending, wall)
        theta, pressure = self._read(wall)
        row[INDEX["theta"]] = theta
        row[INDEX["pressure"]] = pressure
        row[INDEX["payload_kg"]] = self._payload_kg()
        self.supervisor.beat(heartbeat)
        self.supervisor.observe(theta, self._sample_time_s())

        reference = None
        finished = False
        if self.supervisor.state in MOVING and self.reference is not None:
            pos, vel, acc, finished = self.reference.sample(self.tick_count, self.dt)
            reference = Reference(self.supervisor.limit_reference(pos), vel, acc)
        if self.supervisor.state not in LATCHED:
            trip = self.supervisor.check(
                theta, pressure, overran, web_alive, reference.theta if reference is not None else None
            )
            if trip:
                self._end_run("stopped", trip.reason, "supervisor", wall)
                self._set_state(trip.state, trip.reason, "supervisor", wall)
        self._watch_liveness(wall)

        self._adapt(theta, pressure, reference, wall)
        u = self.driver.safe_output_v
        if self.supervisor.state in MOVING and self.reference is not None and reference is not None:
            tracker = self._mover if self.reference.purpose == "move" and self._mover is not None else self.controller
            command = tracker.update(t, self.dt, reference, Measurement(theta, pressure, self.model_payload_kg))
            row[INDEX["theta_d"]], row[INDEX["omega_d"]] = reference.theta, reference.omega
            row[INDEX["pressure_d"]] = command.pressure_desired_gauge
            row[INDEX["u_ff"]], row[INDEX["u_fb"]] = command.feedforward, command.feedback
            row[INDEX["p_term"]], row[INDEX["i_term"]], row[INDEX["d_term"]] = (
                command.p_term,
                command.i_term,
                command.d_term,
            )
            row[INDEX["run_id"]] = self.reference.run_id or 0
            if math.isfinite(command.u):
                u = self.supervisor.output(command.u)
            else:
                self._end_run("stopped", "non-finite controller output", "supervisor", wall)
                self._set_state(State.HOLD, "non-finite controller output", "supervisor", wall)
                u = self.driver.safe_output_v
        else:
            finished = False
        try:
            self.driver.write(u)
        except DriverFault as exc:
            self._fault(
                f"driver write failed: {exc}", wall, run_status="aborted" if isinstance(exc, RigLost) else "failed"
            )
            self._write_safe()
            u = self.driver.safe_output_v
        self._last_u = u
        row[INDEX["u"]] = u
        if finished:
            self._finish_reference(theta, row[INDEX["theta_d"]], wall)
        if self.tick_count % max(1, round(DRIVER_INFO_PERIOD_S / self.dt)) == 0:
            self._event("driver_info", wall, "control", self.driver.info())

    def _watch_liveness(self, wall: float) -> None:
        """A silent web process or a late loop, recorded when it starts and when it ends, in every state:
        at rest it trips nothing (the valve is at centre already), but it is never unrecorded."""
        sup = self.supervisor
        now = (sup.silent_web(), sup.late_loop())
        if now == self._liveness:
            return
        self._liveness = now
        data = {
            "web_silent": now[0],
            "loop_late": now[1],
            "heartbeat_silent_s": sup.heartbeat_silent_s,
            "overruns_in_a_row": sup.overruns_in_a_row,
        }
        log.warning("liveness: %s in %s", ", ".join(f"{k} {v}" for k, v in data.items()), sup.state.name)
        self._event("liveness", wall, "supervisor", {**data, "state": sup.state.name})

    def _adapt(self, theta: float, pressure: float, reference: Reference | None, wall: float) -> None:
        """The payload estimate every tick; during a run, the payload the model is told and the scheduled
        gains (handed over bumplessly, recorded as events)."""
        row = self._row
        row[INDEX["payload_model_kg"]] = self.model_payload_kg
        if not (math.isfinite(theta) and math.isfinite(pressure)):
            return
        in_run = self.supervisor.state == State.RUNNING and reference is not None and self._run_id() is not None
        out = self.adaptive.tick(
            theta,
            pressure,
            self.dt,
            self.typed_payload_kg,
            self.controller if in_run else None,
            reference if in_run else None,
        )
        if in_run:
            self.model_payload_kg = out.model_payload_kg
            if out.gains is not None:
                self.controller.set_gains(out.gains)
            for kind, data in out.events:
                self._event(kind, wall, "schedule", json_safe(data))
        row[INDEX["payload_model_kg"]] = self.model_payload_kg
        row[INDEX["payload_estimate_kg"]] = out.estimate_kg
        row[INDEX["payload_estimate_sigma_kg"]] = out.sigma_kg
        row[INDEX["payload_estimate_confidence"]] = out.confidence

    def _fresh_reading(self, wall: float, what: str) -> tuple[float, float]:
        """The angle and pressure a command decides on: this tick's sample (read now if the tick has not read
        yet), or one at most FRESH_SAMPLE_TICKS old; refused if the rig has none, or faults on the read."""
        before = self.supervisor.state
        reading = self._read(wall)
        if self.supervisor.state != before and self.supervisor.state in LATCHED:
            raise _Refused("state", f"cannot {what}: {self.supervisor.reason}")
        if self._fresh_tick is None:
            raise _Refused("state", f"cannot {what}: no sample from the rig yet")
        age = self.tick_count - self._fresh_tick
        if age > FRESH_SAMPLE_TICKS:
            raise _Refused("state", f"cannot {what}: no fresh sample from the rig for {age * self.dt:.3f} s")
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

    def _driver_info(self) -> dict[str, Any]:
        try:
            return self.driver.info()
        except Exception as exc:  # a run's end is recorded whatever the driver can say
            return {"error": _describe(exc)}

    def _payload_kg(self) -> float:
        """The payload on the arm as the rig says it (simulated; a device's load cell, or the emulator's person);
        where it cannot say, the payload the controller assumes."""
        last = self._last_sample
        if last is not None and last.payload_kg is not None:
            return last.payload_kg
        return self._payload_driver.payload_kg if self._payload_driver is not None else self.model_payload_kg

    def _fail(self, exc: BaseException, wall: float) -> None:
        """Whatever went wrong inside the tick: safe output at once, then FAULT with the reason recorded."""
        self._write_safe()
        self._last_u = self.driver.safe_output_v
        self._row[INDEX["u"]] = self._last_u
        reason = f"exception in the control tick: {_describe(exc)}"
        log.error("%s", reason, exc_info=exc)
        try:
            self._fault(reason, wall, actor="control")
        except Exception:
            self.supervisor.trip(State.FAULT, reason)  # the record failed; the state must not

    def _write_safe(self) -> None:
        try:
            self.driver.write_safe()
        except Exception:
            log.exception("the driver's safe output failed")

    def close(self, reason: str, wall: float, *, fault: bool = True) -> None:
        """The process's last act: end any run, record why, and leave the valve at its safe output."""
        self._write_safe()
        try:
            self._end_run("aborted", reason, "control", wall)
            if fault:
                self._set_state(State.FAULT, reason, "control", wall)
        finally:
            self._write_safe()

    def _finish_reference(self, theta: float, target: float, wall: float) -> None:
        ref = self.reference
        assert ref is not None
        if ref.run_id is not None:
            self.emit(c.Event("run_completed", self.tick_count, wall, "control", ref.run_id, self._run_figures()))
            self.reference = None
            self._set_state(State.IDLE, f"run {ref.run_id} completed", "control", wall)
            return
        late = (self.tick_count - ref.start_tick) * self.dt - ref.trajectory.duration_s
        there = abs(theta - target) < LOWERING_DONE_BAND_RAD
        if ref.purpose == "position" and self._pending_start is not None:
            if there:
                self._start_due = True  # the run begins at the next tick's start, as one a command starts
            elif late > LOWERING_GRACE_S:
                run_id = self._pending_start.run_id
                self._end_run(
                    "failed",
                    f"the arm stayed at {math.degrees(theta):.1f} deg, {math.degrees(abs(theta - target)):.1f} deg "
                    f"from the start, {LOWERING_GRACE_S:g} s after the ramp ended",
                    "control",
                    wall,
                )
                self._set_state(State.IDLE, f"positioning for run {run_id} did not reach the start", "control", wall)
            return
        if ref.purpose == "move":
            self._settled_ticks = self._settled_ticks + 1 if abs(theta - target) < MOVE_DONE_BAND_RAD else 0
            there = self._settled_ticks * self.dt >= MOVE_SETTLE_S
        if there or late > LOWERING_GRACE_S:
            self.reference = None
            done = "lowered" if ref.purpose == "lower" else f"moved to {math.degrees(theta):.1f} deg"
            self._set_state(State.IDLE, done, "control", wall)

    def _end_run(self, status: str, reason: str, actor: str, wall: float) -> None:
        pending, self._pending_start, self._start_due = self._pending_start, None, False
        if pending is not None:
            # a run still positioning ends before its start: its record says why, and it has no samples
            self.emit(
                c.Event(
                    "run_ended",
                    self.tick_count,
                    wall,
                    actor,
                    pending.run_id,
                    {"status": status, "reason": f"during its positioning ramp: {reason}", **self._run_figures()},
                )
            )
        if self.reference is not None and self.reference.run_id is not None:
            self.emit(
                c.Event(
                    "run_ended",
                    self.tick_count,
                    wall,
                    actor,
                    self.reference.run_id,
                    {"status": status, "reason": reason, **self._run_figures()},
                )
            )
        self.reference = None

    def _run_figures(self) -> dict[str, Any]:
        """What a run's end event says about the link: the driver's figures now, and the stale reads the loop
        counted in the run (where the driver counts its own stale reads and exchanges, also their change over
        the run, since the driver's are counted from its opening)."""
        driver = self._driver_info()
        during: dict[str, Any] = {"stale_reads": self._run_stale_reads}
        for key in ("stale_reads", "exchanges"):
            now, then = driver.get(key), self._run_driver.get(key)
            if isinstance(now, int) and isinstance(then, int):
                during[f"driver_{key}"] = now - then
        return {"driver": driver, "during_run": during}

    def _fault(self, reason: str, wall: float, actor: str = "driver", run_status: str = "failed") -> None:
        before = self.supervisor.state
        self._end_run(run_status, reason, actor, wall)
        self._set_state(State.FAULT, reason, actor, wall)
        # a lost link faults every tick: say how it looks once, at the trip (a driver's figures are not free to
        # gather every tick); how it moves later, e.g. stale reads before the socket's loss, the once-a-second
        # report shows
        if self.supervisor.state != before:
            self._event("driver_info", wall, "control", self._driver_info())

    def _set_state(self, state: State, reason: str, actor: str, wall: float, run_id: int | None = None) -> None:
        """The one way the state changes: applied, then recorded as a state event."""
        old = self.supervisor.state
        if state in LATCHED:
            if not self.supervisor.trip(state, reason):
                return
            self.reference = None
        else:
            self.supervisor.enter(state, reason)
        if old != state or state in LATCHED:
            level = logging.WARNING if state in LATCHED else logging.INFO
            log.log(level, "state %s -> %s: %s (%s)", old.name, state.name, reason, actor)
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


def _describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class _Refused(Exception):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


_HANDLERS = {
    c.EStop: ControlLoop._estop,
    c.Hold: ControlLoop._hold,
    c.Shutdown: ControlLoop._shutdown,
    c.Reset: ControlLoop._reset,
    c.StartRun: ControlLoop._start_run,
    c.StopRun: ControlLoop._stop_run,
    c.SetController: ControlLoop._set_controller,
    c.SetGains: ControlLoop._set_gains,
    c.Lower: ControlLoop._lower,
    c.Move: ControlLoop._move,
    c.SimPayload: ControlLoop._sim_payload,
}
