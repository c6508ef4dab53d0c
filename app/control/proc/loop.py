"""One control tick: commands -> driver.read -> supervisor -> controller -> supervisor -> driver.write.

Pure with respect to time: the process that runs it passes the clock in, so tests drive it tick by tick.

Every way out of a tick leaves the valve at a supervised output: an exception anywhere in the tick
writes the driver's safe output at once and latches FAULT with the exception's text. The loop is built up
by job: its state and record (state.py), its sensing (sensing.py), the operator's commands (handlers.py),
and here the tick itself (_tick: read -> supervise -> update -> write) and the payload adaptation.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import cast

import numpy as np

from app.control.drivers import Driver, DriverFault, PayloadDriver, RigLost, check_rate
from app.control.proc.adaptive import Adaptive, rig_estimator_params
from app.control.proc.handlers import CommandHandlers
from app.control.proc.reference import (
    LOWERING_DONE_BAND_RAD,
    LOWERING_GRACE_S,
    MOVE_DONE_BAND_RAD,
    MOVE_SETTLE_S,
    Purpose,
)
from app.control.proc.sensing import FRESH_SAMPLE_TICKS
from app.control.proc.state import log
from app.control.proc.supervisor import Supervisor
from app.control.shared import commands as c
from app.control.shared.ring import FIELDS, INDEX
from app.control.shared.safety import LATCHED, MOVING, Limits, State, Trip
from app.json_safe import json_safe
from pamcore.controllers import Measurement, Reference, make_controller
from pamcore.plant import nominal_model

__all__ = ["FRESH_SAMPLE_TICKS", "ControlLoop"]

READ_DEADLINE_FRACTION = 0.5  # of the period: a read later than this is stale
DRIVER_INFO_PERIOD_S = 1.0  # how often the driver's link figures (round trip, stale reads) go out


class ControlLoop(CommandHandlers):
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
        self.controller = make_controller(controller)
        self.tick_count = first_tick
        self.seq = first_seq
        self.reference = None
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
        self._last_sample = None
        self._fresh_tick = None
        self._read_tick = None
        self._tick_reading = (math.nan, math.nan)
        self._run_stale_reads = 0
        self._run_driver = {}
        self._pending_start = None
        self._start_due = False
        self._mover = None
        self._settled_ticks = 0
        self._liveness = (False, False)
        self._read_deadline_s = READ_DEADLINE_FRACTION * dt
        if initial is not None:
            self._set_state(initial.state, initial.reason, "control", 0.0)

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
        """The operator's commands, then read -> supervise -> update -> write."""
        self._start_row()
        self._commands(commands, wall)
        theta, pressure = self._sense(wall, heartbeat)
        reference, finished = self._supervise(theta, pressure, overran, web_alive, wall)
        self._adapt(theta, pressure, reference, wall)
        u, tracked = self._update(t, theta, pressure, reference, wall)
        self._write(u, wall)
        if finished and tracked:
            self._finish_reference(theta, self._row[INDEX["theta_d"]], wall)
        if self.tick_count % max(1, round(DRIVER_INFO_PERIOD_S / self.dt)) == 0:
            self._event(c.EventKind.DRIVER_INFO, wall, "control", self.driver.info())

    def _start_row(self) -> None:
        row = self._row
        row[:] = math.nan
        row[INDEX["u_ff"]] = row[INDEX["u_fb"]] = 0.0
        row[INDEX["run_id"]] = 0
        row[INDEX["u"]] = self.driver.safe_output_v

    def _commands(self, commands: list[c.Envelope], wall: float) -> None:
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

    def _sense(self, wall: float, heartbeat: float) -> tuple[float, float]:
        """Read: this tick's sample, and what the supervisor watches of it (its time, the heartbeat)."""
        theta, pressure = self._read(wall)
        row = self._row
        row[INDEX["theta"]] = theta
        row[INDEX["pressure"]] = pressure
        row[INDEX["payload_kg"]] = self._payload_kg()
        self.supervisor.beat(heartbeat)
        self.supervisor.observe(theta, self._sample_time_s())
        return theta, pressure

    def _supervise(
        self, theta: float, pressure: float, overran: bool, web_alive: bool, wall: float
    ) -> tuple[Reference | None, bool]:
        """This tick's reference (rate-limited) and whether it has ended; any trip applied and recorded."""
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
        return reference, finished

    def _update(
        self, t: float, theta: float, pressure: float, reference: Reference | None, wall: float
    ) -> tuple[float, bool]:
        """Update: the valve command (supervised), and whether a reference was tracked this tick."""
        row = self._row
        if not (self.supervisor.state in MOVING and self.reference is not None and reference is not None):
            return self.driver.safe_output_v, False
        moving = self.reference.purpose == Purpose.MOVE and self._mover is not None
        tracker = self._mover if moving and self._mover is not None else self.controller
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
            return self.supervisor.output(command.u), True
        self._end_run("stopped", "non-finite controller output", "supervisor", wall)
        self._set_state(State.HOLD, "non-finite controller output", "supervisor", wall)
        return self.driver.safe_output_v, True

    def _write(self, u: float, wall: float) -> None:
        """Write: the command to the driver; a failed write faults, with the safe output written instead."""
        try:
            self.driver.write(u)
        except DriverFault as exc:
            self._fault(
                f"driver write failed: {exc}", wall, run_status="aborted" if isinstance(exc, RigLost) else "failed"
            )
            self._write_safe()
            u = self.driver.safe_output_v
        self._last_u = u
        self._row[INDEX["u"]] = u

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
        self._event(c.EventKind.LIVENESS, wall, "supervisor", {**data, "state": sup.state.name})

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

    def _finish_reference(self, theta: float, target: float, wall: float) -> None:
        ref = self.reference
        assert ref is not None
        if ref.run_id is not None:
            self.emit(
                c.Event(c.EventKind.RUN_COMPLETED, self.tick_count, wall, "control", ref.run_id, self._run_figures())
            )
            self.reference = None
            self._set_state(State.IDLE, f"run {ref.run_id} completed", "control", wall)
            return
        late = (self.tick_count - ref.start_tick) * self.dt - ref.trajectory.duration_s
        there = abs(theta - target) < LOWERING_DONE_BAND_RAD
        if ref.purpose == Purpose.POSITION and self._pending_start is not None:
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
        if ref.purpose == Purpose.MOVE:
            self._settled_ticks = self._settled_ticks + 1 if abs(theta - target) < MOVE_DONE_BAND_RAD else 0
            there = self._settled_ticks * self.dt >= MOVE_SETTLE_S
        if there or late > LOWERING_GRACE_S:
            self.reference = None
            done = "lowered" if ref.purpose == Purpose.LOWER else f"moved to {math.degrees(theta):.1f} deg"
            self._set_state(State.IDLE, done, "control", wall)
