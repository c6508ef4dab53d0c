"""Messages between the web process and the control process (pickled through multiprocessing queues).

The kinds of event and the codes of a refusal are enums, compared as such on both sides. They are str
enums: an event's kind is stored (the events table) and sent (JSON) as its value, unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from pamcore.controllers.gains import GainChanges
from pamcore.gain_schedule import GainSchedule
from pamcore.trajectory import Trajectory


@dataclass(frozen=True)
class StartRun:
    run_id: int
    trajectory: Trajectory
    controller: str
    gains: GainChanges
    payload_kg: float
    actor: str
    feed_estimate: bool = False  # the feedforward and the schedule use the online estimate, not the typed payload
    schedule: GainSchedule | None = None  # gains scheduled on that payload, tick by tick
    # the arm away from the trajectory's start: None refuses the start; a rate moves it there first (POSITIONING)
    position_rate_rad_s: float | None = None


@dataclass(frozen=True)
class StopRun:
    actor: str
    reason: str = "operator stop"


@dataclass(frozen=True)
class SetController:
    controller: str
    gains: GainChanges
    actor: str


@dataclass(frozen=True)
class SetGains:
    changes: GainChanges
    actor: str


@dataclass(frozen=True)
class EStop:
    actor: str


@dataclass(frozen=True)
class Reset:
    actor: str


@dataclass(frozen=True)
class Lower:
    target_rad: float
    rate_rad_s: float
    actor: str


@dataclass(frozen=True)
class Move:
    """Move the arm from IDLE to an angle, up or down, on a linear ramp at a limited rate (POSITIONING)."""

    target_rad: float
    rate_rad_s: float
    actor: str


@dataclass(frozen=True)
class SimPayload:
    payload_kg: float
    ramp_s: float
    actor: str


@dataclass(frozen=True)
class Hold:
    """Hold the arm where it is (the web process's own supervision: operator presence lost)."""

    reason: str
    actor: str = "system"


@dataclass(frozen=True)
class Shutdown:
    actor: str = "system"


Command = StartRun | StopRun | SetController | SetGains | EStop | Reset | Lower | Move | SimPayload | Hold | Shutdown


@dataclass(frozen=True)
class Envelope:
    id: int
    command: Command


class EventKind(StrEnum):
    # the control process's life
    READY = "ready"
    START_FAILED = "start_failed"
    EXITED = "exited"
    # noted by the web process's client when the control process dies, and when it has restarted it
    CONTROL_LOST = "control_lost"
    CONTROL_RESTARTED = "control_restarted"
    # the loop
    STATE = "state"
    RUN_STARTED = "run_started"
    RUN_ENDED = "run_ended"
    RUN_COMPLETED = "run_completed"
    DRIVER_INFO = "driver_info"  # the link's figures, once a second and at a trip
    LIVENESS = "liveness"
    CONTROLLER_SWITCHED = "controller_switched"
    GAIN_CHANGE = "gain_change"
    PAYLOAD_CHANGE = "payload_change"
    # the payload adaptation (app/control/proc/adaptive.py, pamcore/gain_schedule.py)
    PAYLOAD_ESTIMATE_USED = "payload_estimate_used"
    SCHEDULE_MOVE = "schedule_move"
    SCHEDULE_SETTLED = "schedule_settled"


RUN_ENDS = (EventKind.RUN_ENDED, EventKind.RUN_COMPLETED)


class RefusalCode(StrEnum):
    STATE = "state"  # not allowed now
    INVALID = "invalid"  # the values refused
    ERROR = "error"  # the loop failed on it


@dataclass(frozen=True)
class Ack:
    """The control process's answer to one command, sent at the tick it took effect (or was refused)."""

    id: int
    ok: bool
    seq: int  # control-process sequence number of the last applied command
    tick: int
    error: str | None = None
    code: RefusalCode | None = None
    applied: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Event:
    """Something that happened in the loop, for the run record and the panel."""

    kind: EventKind
    tick: int
    wall: float
    actor: str
    run_id: int | None = None
    data: dict[str, Any] = field(default_factory=dict)
