"""The loop's state and its record: every change of state, every event, a run's end, the safe exits.

Every change of state, whatever asks for it (a command, the supervisor, an exception), goes through
_set_state, which records it as an event. The command handlers (handlers.py), the sensing (sensing.py)
and the tick (loop.py) build on this class; ControlLoop (loop.py) sets every attribute declared here.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import numpy as np

from app.control.drivers import Capabilities, Driver, PayloadDriver, Sample
from app.control.proc.adaptive import Adaptive
from app.control.proc.reference import ActiveReference
from app.control.proc.supervisor import Supervisor
from app.control.shared import commands as c
from app.control.shared.commands import RefusalCode
from app.control.shared.ring import INDEX
from app.control.shared.safety import LATCHED, State
from app.json_safe import json_safe
from pamcore.controllers import Controller, Measurement
from pamcore.payload_estimate import EstimatorParams

log = logging.getLogger("pamlab.control")


class Refused(Exception):
    """A command not applied: its Ack says why, and its code (not now, or the values)."""

    def __init__(self, code: RefusalCode, message: str) -> None:
        super().__init__(message)
        self.code = code
        self.message = message


def describe(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {exc}"


class LoopState:
    driver: Driver
    capabilities: Capabilities
    dt: float
    supervisor: Supervisor
    controller: Controller
    tick_count: int
    seq: int
    reference: ActiveReference | None
    model_payload_kg: float
    typed_payload_kg: float
    estimator_params: EstimatorParams
    adaptive: Adaptive
    shutdown: bool
    _emit: Callable[[c.Ack | c.Event], None]
    _payload_driver: PayloadDriver | None
    _row: np.ndarray
    _last_u: float
    _last_theta: float
    _last_pressure: float
    _last_sample: Sample | None
    _fresh_tick: int | None  # the tick of the last fresh sample
    _read_tick: int | None  # the tick the driver was last read in, and what it gave
    _tick_reading: tuple[float, float]
    _run_stale_reads: int  # stale ticks since the run started, for its end event
    _run_driver: dict[str, Any]  # the driver's figures at the run's start
    _pending_start: c.StartRun | None  # a run waiting for its positioning ramp
    _start_due: bool  # the positioning ramp has brought the arm to the run's start
    _mover: Controller | None  # what tracks an operator's move (not the active controller)
    _settled_ticks: int  # ticks the moved arm has been at its target, after the ramp
    _liveness: tuple[bool, bool]  # (web process silent, loop late), as last recorded
    _read_deadline_s: float

    def emit(self, message: c.Ack | c.Event) -> None:
        # a message that cannot leave must not take the tick (and the valve) with it
        try:
            self._emit(message)
        except Exception:
            log.exception("could not send %s", type(message).__name__)

    def _event(
        self, kind: c.EventKind, wall: float, actor: str, data: dict[str, Any], run_id: int | None = None
    ) -> None:
        self.emit(c.Event(kind, self.tick_count, wall, actor, run_id if run_id is not None else self._run_id(), data))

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
                    c.EventKind.STATE,
                    self.tick_count,
                    wall,
                    actor,
                    run_id,
                    {"old": old.name, "new": state.name, "reason": reason},
                )
            )

    def _fault(self, reason: str, wall: float, actor: str = "driver", run_status: str = "failed") -> None:
        before = self.supervisor.state
        self._end_run(run_status, reason, actor, wall)
        self._set_state(State.FAULT, reason, actor, wall)
        # a lost link faults every tick: say how it looks once, at the trip (a driver's figures are not free to
        # gather every tick); how it moves later, e.g. stale reads before the socket's loss, the once-a-second
        # report shows
        if self.supervisor.state != before:
            self._event(c.EventKind.DRIVER_INFO, wall, "control", self._driver_info())

    def _fail(self, exc: BaseException, wall: float) -> None:
        """Whatever went wrong inside the tick: safe output at once, then FAULT with the reason recorded."""
        self._write_safe()
        self._last_u = self.driver.safe_output_v
        self._row[INDEX["u"]] = self._last_u
        reason = f"exception in the control tick: {describe(exc)}"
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

    def _end_run(self, status: str, reason: str, actor: str, wall: float) -> None:
        pending, self._pending_start, self._start_due = self._pending_start, None, False
        if pending is not None:
            # a run still positioning ends before its start: its record says why, and it has no samples
            self.emit(
                c.Event(
                    c.EventKind.RUN_ENDED,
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
                    c.EventKind.RUN_ENDED,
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

    def _driver_info(self) -> dict[str, Any]:
        try:
            return self.driver.info()
        except Exception as exc:  # a run's end is recorded whatever the driver can say
            return {"error": describe(exc)}

    def _run_id(self) -> int | None:
        return self.reference.run_id if self.reference is not None else None

    def _measurement(self) -> Measurement:
        return Measurement(self._last_theta, self._last_pressure, self.model_payload_kg)

    def _controller_status(self) -> dict[str, Any]:
        # an unbounded limit (inf) travels as None: the status goes on to JSON and the database
        return {"controller": self.controller.name, "gains": json_safe(self.controller.describe_gains())}

    def _status(self) -> dict[str, Any]:
        return {"state": self.supervisor.state.name, "reason": self.supervisor.reason}
