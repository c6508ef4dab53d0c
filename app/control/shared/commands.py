"""Messages between the web process and the control process (pickled through multiprocessing queues)."""

from __future__ import annotations

from dataclasses import dataclass, field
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


@dataclass(frozen=True)
class Ack:
    """The control process's answer to one command, sent at the tick it took effect (or was refused)."""

    id: int
    ok: bool
    seq: int  # control-process sequence number of the last applied command
    tick: int
    error: str | None = None
    code: str | None = None  # "state": not allowed now; "invalid": values refused; "error": the loop failed
    applied: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Event:
    """Something that happened in the loop, for the run record and the panel."""

    kind: str
    tick: int
    wall: float
    actor: str
    run_id: int | None = None
    data: dict[str, Any] = field(default_factory=dict)
