"""The supervisor between controller and driver: it owns the safe state and the limits.

Safe state is HOLD: the valve at its closed centre, so the muscles keep their air and the arm stays
where it is. Every fault ends in a latched HOLD (or ESTOP / FAULT), cleared only by an operator reset.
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


LATCHED = (State.HOLD, State.ESTOP, State.FAULT)
# a later trip may only escalate: HOLD < FAULT < ESTOP
_SEVERITY = {State.HOLD: 1, State.FAULT: 2, State.ESTOP: 3}


@dataclass(frozen=True, kw_only=True)
class Limits:
    angle_min_deg: float = bounded(-3.0, "deg", -20.0, 10.0, "below this the angle reading is a fault")
    angle_max_deg: float = bounded(108.0, "deg", 90.0, 130.0, "above this the angle reading is a fault")
    pressure_min_pa: float = bounded(-30e3, "Pa", -101e3, 0.0, "gauge; lower readings are a sensor fault")
    pressure_max_pa: float = bounded(0.9e6, "Pa", 1e5, 2e6, "gauge; over-pressure trips to HOLD")
    heartbeat_timeout_s: float = bounded(0.25, "s", 0.005, 5.0, "web process alive but silent this long: HOLD")
    tick_s: float = bounded(1e-3, "s", 1e-4, 0.1, "loop period, to count the heartbeat's silence in ticks")
    consecutive_overruns: float = bounded(25, "-", 1, 1000, "this many late ticks in a row: HOLD")
    lowering_vent_limit_v: float = bounded(1.5, "V", 0.1, 5.0, "largest valve offset while lowering")

    def __post_init__(self) -> None:
        check_bounds(self)


@dataclass
class Supervisor:
    limits: Limits
    state: State = State.IDLE
    reason: str = ""
    overruns_in_a_row: int = 0
    _last_beat: float = math.nan
    _silent_ticks: int = 0

    def trip(self, state: State, reason: str) -> bool:
        """Enter a latched state; returns whether the state changed."""
        if self.state in LATCHED and _SEVERITY[self.state] >= _SEVERITY[state]:
            return False
        self.state = state
        self.reason = reason
        return True

    def check(
        self, theta: float, pressure: float, heartbeat: float, overran: bool, web_alive: bool = True
    ) -> str | None:
        """The reason to hold, if any, for this tick's inputs.

        The heartbeat's silence is counted in ticks the loop ran, not in wall time: when the whole
        machine stalls (a virtual machine descheduled by its host) the web process could not beat either,
        and that is not its fault. The web process's death shows at once through web_alive.
        """
        self.overruns_in_a_row = self.overruns_in_a_row + 1 if overran else 0
        if heartbeat != self._last_beat:
            self._last_beat = heartbeat
            self._silent_ticks = 0
        else:
            self._silent_ticks += 1
        lim = self.limits
        if not web_alive:
            return "web process gone"
        reading = self.check_reading(theta, pressure)
        if reading:
            return reading
        if self._silent_ticks * lim.tick_s > lim.heartbeat_timeout_s:
            return f"web process heartbeat lost ({self._silent_ticks} ticks)"
        if self.overruns_in_a_row >= lim.consecutive_overruns:
            return f"{self.overruns_in_a_row} loop overruns in a row"
        return None

    def check_reading(self, theta: float, pressure: float) -> str | None:
        """The reason the sensor readings are not to be trusted, if any."""
        lim = self.limits
        if not (math.isfinite(theta) and math.isfinite(pressure)):
            return "non-finite sensor value"
        if not math.radians(lim.angle_min_deg) <= theta <= math.radians(lim.angle_max_deg):
            return f"angle {math.degrees(theta):.1f} deg outside {lim.angle_min_deg}..{lim.angle_max_deg}"
        if not lim.pressure_min_pa <= pressure <= lim.pressure_max_pa:
            low, high = lim.pressure_min_pa / 1e3, lim.pressure_max_pa / 1e3
            return f"pressure {pressure / 1e3:.0f} kPa outside {low:.0f}..{high:.0f} kPa"
        return None

    def limit(self, u: float) -> float:
        """The command the driver may apply in the current state."""
        if self.state in (State.RUNNING, State.LOWERING) and not math.isfinite(u):
            self.trip(State.HOLD, "non-finite controller output")
        if self.state == State.RUNNING:
            return min(max(u, -5.0), 5.0)
        if self.state == State.LOWERING:
            v = self.limits.lowering_vent_limit_v
            return min(max(u, -v), v)
        return 0.0  # IDLE and every latched state: closed centre
