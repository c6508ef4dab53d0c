"""The safety states, the trip a supervisor returns, and the limits: what both processes name.

The supervisor that decides (app/control/proc/supervisor.py) runs in the control process; the web process
reads the same states from the telemetry ring and builds the Limits it hands to the control process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

from pamcore.params import bounded, check_bounds


class State(IntEnum):
    IDLE = 0
    RUNNING = 1
    HOLD = 2
    LOWERING = 3
    ESTOP = 4
    FAULT = 5
    POSITIONING = 6  # an operator's move, or the ramp that brings the arm to a run's start


LATCHED = (State.HOLD, State.ESTOP, State.FAULT)
MOVING = (State.RUNNING, State.LOWERING, State.POSITIONING)


@dataclass(frozen=True, kw_only=True)
class Limits:
    angle_min_deg: float = bounded(-3.0, "deg", -20.0, 10.0, "below this the angle reading is a fault")
    angle_max_deg: float = bounded(108.0, "deg", 90.0, 130.0, "above this the arm is out of range: HOLD")
    pressure_min_pa: float = bounded(-30e3, "Pa", -101e3, 0.0, "gauge; lower readings are a sensor fault")
    pressure_max_pa: float = bounded(0.9e6, "Pa", 1e5, 2e6, "gauge; over-pressure trips to HOLD")
    heartbeat_timeout_s: float = bounded(1.0, "s", 0.05, 10.0, "web process alive but silent this long: HOLD if moving")
    tick_s: float = bounded(1e-3, "s", 1e-4, 0.1, "loop period, to count silences in ticks")
    consecutive_overruns: float = bounded(25, "-", 1, 1000, "this many late ticks in a row: HOLD if moving")
    lowering_vent_limit_v: float = bounded(1.5, "V", 0.1, 5.0, "largest valve offset while lowering")
    following_error_deg: float = bounded(40.0, "deg", 1.0, 90.0, "|theta_d - theta| above this ...")
    following_error_s: float = bounded(2.0, "s", 0.01, 10.0, "... for longer than this: HOLD")
    max_speed_deg_s: float = bounded(90.0, "deg/s", 5.0, 500.0, "|measured rate| above this: HOLD")
    speed_window_s: float = bounded(0.05, "s", 0.002, 0.5, "the measured rate is the angle's change over this")
    stale_reads: float = bounded(10, "-", 1, 1000, "this many stale driver reads in a row: FAULT")
    max_rate_rad_s: float = bounded(math.radians(30.0), "rad/s", 0.01, 2.0, "reference rate, enforced per tick")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass(frozen=True)
class Trip:
    state: State
    reason: str
