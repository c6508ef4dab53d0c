"""The supervisor between controller and driver: it owns the safe state and the limits.

Safe state is HOLD: the valve at its closed centre, so the muscles keep their air and the arm stays
where it is. Every fault ends in a latched HOLD (or ESTOP / FAULT), cleared only by an operator reset.
The supervisor only decides: it returns a Trip, and the loop's one state-change function applies and
records it, so no transition goes unrecorded.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from app.control.shared.safety import LATCHED, MOVING, Limits, State, Trip
from pamcore.valve import COMMAND_LIMIT_V

# a later trip may only escalate: HOLD < FAULT < ESTOP
_SEVERITY = {State.HOLD: 1, State.FAULT: 2, State.ESTOP: 3}
RECOVERY_MARGIN_RAD = math.radians(2.0)  # a recovery lowering may not rise more than this above its start
_CLOCK_EPSILON_S = 1e-9  # sample times are sums of periods: rounding must not decide whether a window is full


@dataclass
class Supervisor:
    limits: Limits
    state: State = State.IDLE
    reason: str = ""
    overruns_in_a_row: int = 0
    stale_in_a_row: int = 0
    recovery_ceiling_rad: float | None = None  # set while lowering an arm that is out of range
    speed: float | None = None  # measured joint speed [rad/s], None until the window has filled
    _last_beat: float = math.nan
    _silent_ticks: int = 0
    _following_ticks: int = 0
    _angles: deque[tuple[float, float]] = field(default_factory=deque)  # (sample time [s], angle [rad])
    _last_reference: float | None = None

    def trip(self, state: State, reason: str) -> bool:
        """Enter a latched state; returns whether the state changed. Only the loop's state change calls it."""
        if self.state in LATCHED and _SEVERITY[self.state] >= _SEVERITY[state]:
            return False
        self.state = state
        self.reason = reason
        return True

    def enter(self, state: State, reason: str) -> None:
        """Enter an unlatched state (the loop's state change calls it)."""
        self.state = state
        self.reason = reason
        self._following_ticks = 0
        self._last_reference = None
        if state != State.LOWERING:
            self.recovery_ceiling_rad = None

    def beat(self, heartbeat: float) -> None:
        """Count the heartbeat's silence in ticks the loop ran, not in wall time: when the whole machine
        stalls the web process could not beat either, and that is not its fault."""
        if heartbeat != self._last_beat:
            self._last_beat = heartbeat
            self._silent_ticks = 0
        else:
            self._silent_ticks += 1

    @property
    def heartbeat_silent_s(self) -> float:
        return self._silent_ticks * self.limits.tick_s

    def silent_web(self) -> bool:
        return self.heartbeat_silent_s > self.limits.heartbeat_timeout_s

    def late_loop(self) -> bool:
        return self.overruns_in_a_row >= self.limits.consecutive_overruns

    def stale(self, is_stale: bool) -> Trip | None:
        self.stale_in_a_row = self.stale_in_a_row + 1 if is_stale else 0
        if self.stale_in_a_row >= self.limits.stale_reads:
            return Trip(State.FAULT, f"sensor stale: {self.stale_in_a_row} reads in a row without a fresh sample")
        return None

    def check(
        self, theta: float, pressure: float, overran: bool, web_alive: bool = True, theta_d: float | None = None
    ) -> Trip | None:
        """The trip this tick's inputs call for, if any. The web process's death shows at once."""
        lim = self.limits
        self.overruns_in_a_row = self.overruns_in_a_row + 1 if overran else 0
        speed = self.speed
        if not web_alive:
            return Trip(State.HOLD, "web process gone")
        reading = self.check_reading(theta, pressure, self.recovery_ceiling_rad)
        if reading:
            return Trip(State.HOLD, reading)
        # a silent web process and a late loop are reasons to stop a motion; at rest (IDLE) the valve is at
        # its closed centre already, and latching HOLD there only makes the operator reset (the loop records
        # them as events instead: see silent_web and late_loop)
        if self.state in MOVING and self.silent_web():
            return Trip(State.HOLD, f"web process heartbeat lost ({self.heartbeat_silent_s:.2f} s)")
        if self.state in MOVING and self.late_loop():
            return Trip(State.HOLD, f"{self.overruns_in_a_row} loop overruns in a row")
        if speed is not None and abs(speed) > math.radians(lim.max_speed_deg_s):
            return Trip(
                State.HOLD, f"over-speed: {math.degrees(abs(speed)):.0f} deg/s above {lim.max_speed_deg_s:.0f} deg/s"
            )
        if theta_d is not None and self.state == State.RUNNING:
            error = abs(theta_d - theta)
            self._following_ticks = self._following_ticks + 1 if error > math.radians(lim.following_error_deg) else 0
            if self._following_ticks * lim.tick_s > lim.following_error_s:
                return Trip(
                    State.HOLD,
                    f"following error {math.degrees(error):.1f} deg above {lim.following_error_deg:.0f} deg "
                    f"for {lim.following_error_s:.2f} s",
                )
        return None

    def observe(self, theta: float, time_s: float) -> None:
        """Every tick, whatever the state: the measured speed is the angle's change over the window, timed
        by the sample's own clock (the device's, where the driver has one). Counted in ticks, a stall of
        the loop would put a long real interval into one tick and read as a burst of speed."""
        samples = self._angles
        if not (math.isfinite(theta) and math.isfinite(time_s)):
            samples.clear()
            self.speed = None
            return
        if samples and time_s <= samples[-1][0]:
            if time_s == samples[-1][0]:
                return  # the same sample again (a stale read): nothing new about the speed
            samples.clear()  # the device's clock restarted or wrapped
        samples.append((time_s, theta))
        horizon = time_s - self.limits.speed_window_s + _CLOCK_EPSILON_S
        while len(samples) > 1 and samples[1][0] <= horizon:
            samples.popleft()
        oldest_s, oldest = samples[0]
        # a full deque means samples closer together than the ticks: the span is shorter, the figure higher
        filled = oldest_s <= horizon or len(samples) >= self._max_samples()
        self.speed = (theta - oldest) / (time_s - oldest_s) if filled and time_s > oldest_s else None

    def _max_samples(self) -> int:
        return 4 * max(1, round(self.limits.speed_window_s / self.limits.tick_s)) + 2

    def check_reading(self, theta: float, pressure: float, ceiling_rad: float | None = None) -> str | None:
        """The reason the sensor readings are not to be trusted or the arm is out of range, if any.

        NaN fails every comparison, so finiteness is tested first and explicitly."""
        lim = self.limits
        if not (math.isfinite(theta) and math.isfinite(pressure)):
            return "non-finite sensor value"
        high = math.radians(lim.angle_max_deg)
        if ceiling_rad is not None:
            high = max(high, ceiling_rad)
        if not math.radians(lim.angle_min_deg) <= theta <= high:
            return f"angle {math.degrees(theta):.1f} deg outside {lim.angle_min_deg}..{lim.angle_max_deg}"
        if not lim.pressure_min_pa <= pressure <= lim.pressure_max_pa:
            low, top = lim.pressure_min_pa / 1e3, lim.pressure_max_pa / 1e3
            return f"pressure {pressure / 1e3:.0f} kPa outside {low:.0f}..{top:.0f} kPa"
        return None

    def limit_reference(self, theta_d: float) -> float:
        """The second line behind the trajectory check: the reference handed to the controller never
        moves faster than the rate limit, whatever trajectory produced it."""
        last = self._last_reference
        if last is not None:
            step = self.limits.max_rate_rad_s * self.limits.tick_s
            theta_d = min(max(theta_d, last - step), last + step)
        self._last_reference = theta_d
        return theta_d

    def output(self, u: float) -> float:
        """The command the driver may apply in the current state (u must be finite: the loop checks)."""
        if self.state == State.RUNNING:
            return min(max(u, -COMMAND_LIMIT_V), COMMAND_LIMIT_V)
        if self.state in (State.LOWERING, State.POSITIONING):
            # a move is as gentle as a lowering: the valve opened no further either way
            v = self.limits.lowering_vent_limit_v
            return min(max(u, -v), v)
        return 0.0  # IDLE and every latched state: closed centre
