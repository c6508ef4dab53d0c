"""Payload-scheduled gains: payload -> gains of one controller, interpolated between tuned payloads, and a
scheduler that moves the applied gains toward the scheduled ones without a bump.

The paper (§4.2 on Fig 5) names gain scheduling on payload as future work and notes that the flat basin
around each optimum is what makes it safe: between knots the gains are interpolated linearly, beyond the
outer knots they are held. The scheduler slews the applied gains toward the schedule's with a first-order
time constant (a payload estimate that jumps does not jump the gains), and hands the controller a new gain
set only when it has moved by a visible step, so the controller's own bumpless change (k_P absorbed into
the integral) applies to each step; it reports when a move starts and when it has settled, for the record.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pamcore.controllers.gains import Gains, with_changes
from pamcore.params import ParameterError, bounded, check_bounds

SWITCH_FIELDS = ("derivative_on_measurement", "max_union")


def _values(gains: Gains) -> dict[str, float]:
    return {f.name: float(getattr(gains, f.name)) for f in dataclasses.fields(gains)}


@dataclass(frozen=True, kw_only=True)
class GainSchedule:
    """Gains of one controller at increasing payloads [kg]."""

    payloads_kg: tuple[float, ...]
    gains: tuple[Gains, ...]
    slew_s: float = bounded(1.0, "s", 0.0, 60.0, "time constant of the move toward newly scheduled gains")
    step_fraction: float = bounded(0.005, "-", 1e-6, 0.5, "a move is handed to the controller in steps this big")

    def __post_init__(self) -> None:
        check_bounds(self)
        if not self.payloads_kg or len(self.payloads_kg) != len(self.gains):
            raise ParameterError("payloads_kg", "needs one gain set per payload, at least one")
        if any(not math.isfinite(m) or m < 0 for m in self.payloads_kg):
            raise ParameterError("payloads_kg", "must be finite and >= 0")
        if any(b <= a for a, b in zip(self.payloads_kg, self.payloads_kg[1:], strict=False)):
            raise ParameterError("payloads_kg", "must increase strictly")
        if len({type(g) for g in self.gains}) != 1:
            raise ParameterError("gains", "all gain sets must be of one controller")

    @property
    def gains_type(self) -> type:
        return type(self.gains[0])

    def at(self, payload_kg: float) -> Gains:
        """The gains at a payload: linear between knots, held beyond them; a switch or a gain that is off
        (infinite) at either neighbour takes the nearer knot's value."""
        knots = self.payloads_kg
        if payload_kg <= knots[0] or len(knots) == 1:
            return self.gains[0]
        if payload_kg >= knots[-1]:
            return self.gains[-1]
        i = int(np.searchsorted(knots, payload_kg, side="right")) - 1
        w = (payload_kg - knots[i]) / (knots[i + 1] - knots[i])
        lo, hi = _values(self.gains[i]), _values(self.gains[i + 1])
        out: dict[str, float | None] = {}
        for name, a in lo.items():
            b = hi[name]
            if name in SWITCH_FIELDS or not (math.isfinite(a) and math.isfinite(b)):
                value = a if w < 0.5 else b
                out[name] = None if value == math.inf else value
            else:
                out[name] = a + w * (b - a)
        return with_changes(self.gains[i], out)


@dataclass
class GainScheduler:
    """Per tick: the gains the controller should have now, from the payload it knows.

    step() returns (gains to apply now or None, an event or None). Events: {"kind": "schedule_move", ...}
    when the scheduled gains move away from the applied ones, {"kind": "schedule_settled", ...} when the
    applied gains have reached them.
    """

    schedule: GainSchedule
    applied: dict[str, float] = field(default_factory=dict)
    _handed: dict[str, float] = field(default_factory=dict)
    _moving: bool = False
    resolution_kg: float = 0.05  # the scheduled gains are looked up again when the payload moves this far
    _steps: dict[str, float] = field(default_factory=dict)  # the visible step of each gain
    _target_for: float = math.nan  # the payload the cached target is for
    _target: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.applied:
            self.applied = _values(self.schedule.gains[0])
        self._handed = dict(self.applied)
        self._steps = {name: self.schedule.step_fraction * self._scale(name) for name in self.applied}

    def start_at(self, payload_kg: float) -> Gains:
        """Begin on the schedule's gains for this payload (at the start of a run, with no move)."""
        gains = self.schedule.at(payload_kg)
        self.applied = _values(gains)
        self._handed = dict(self.applied)
        self._target, self._target_for = dict(self.applied), payload_kg
        self._moving = False
        return gains

    def _scale(self, name: str) -> float:
        values = [_values(g)[name] for g in self.schedule.gains]
        finite = [abs(v) for v in values if math.isfinite(v)]
        return max(max(finite, default=1.0), 1e-9)

    def step(self, payload_kg: float, dt: float) -> tuple[Gains | None, dict[str, Any] | None]:
        if not abs(payload_kg - self._target_for) < self.resolution_kg:
            self._target = _values(self.schedule.at(payload_kg))
            self._target_for = payload_kg
        elif not self._moving and self.applied == self._target:
            return None, None  # settled on an unchanged target: nothing to do this tick
        target = self._target
        tau = self.schedule.slew_s
        alpha = 1.0 if tau <= 0 else dt / (tau + dt)
        event: dict[str, Any] | None = None
        far = False
        for name, goal in target.items():
            now = self.applied[name]
            if name in SWITCH_FIELDS or not (math.isfinite(now) and math.isfinite(goal)):
                self.applied[name] = goal
            else:
                self.applied[name] = now + alpha * (goal - now)
            if not self._close(self.applied[name], goal, self._steps[name]):
                far = True
        if far and not self._moving:
            self._moving = True
            event = {"kind": "schedule_move", "payload_kg": payload_kg, "target": _json(target)}
        handed = None
        differs = any(not self._close(self.applied[n], self._handed[n], self._steps[n]) for n in target)
        if self._moving and not far:
            # settle exactly on the target
            self.applied = dict(target)
            self._moving = False
            event = {"kind": "schedule_settled", "payload_kg": payload_kg, "gains": _json(target)}
            differs = self.applied != self._handed
        if differs:
            self._handed = dict(self.applied)
            handed = with_changes(
                self.schedule.gains[0], {k: (None if v == math.inf else v) for k, v in self.applied.items()}
            )
        return handed, event

    @staticmethod
    def _close(a: float, b: float, step: float) -> bool:
        if not (math.isfinite(a) and math.isfinite(b)):
            return a == b
        return abs(a - b) < step


def _json(values: dict[str, float]) -> dict[str, float | None]:
    return {k: (v if math.isfinite(v) else None) for k, v in values.items()}


Score = Callable[[list[Gains], np.ndarray], tuple[np.ndarray, np.ndarray]]
"""(gain sets, payload of each run [kg]) -> (nu, omega) of each run, e.g. pamcore.batch.score_runs."""


@dataclass(frozen=True)
class ScheduleCheck:
    """The schedule against fixed gain sets at each checked payload: J (eq 18) of the scheduled gains and
    of the best fixed set, normalised over {scheduled, every fixed set} at that payload."""

    payloads_kg: tuple[float, ...]
    j_scheduled: tuple[float, ...]
    j_best_fixed: tuple[float, ...]
    best_fixed: tuple[int, ...]  # index of the best fixed set at each payload

    @property
    def losses_kg(self) -> tuple[float, ...]:
        """Payloads where the schedule is worse than the best fixed set."""
        return tuple(m for m, s, f in zip(self.payloads_kg, self.j_scheduled, self.j_best_fixed, strict=True) if s > f)

    @property
    def at_least_as_good(self) -> bool:
        return not self.losses_kg


def _j(nu: np.ndarray, omega: np.ndarray, w_nu: float, w_omega: float) -> np.ndarray:
    """Eq 18 along the last axis (its minimum normalises)."""
    return w_nu * nu / np.min(nu, axis=-1, keepdims=True) + w_omega * omega / np.min(omega, axis=-1, keepdims=True)


def refine_schedule(
    schedule: GainSchedule,
    fixed: Sequence[Gains],
    payloads_kg: Sequence[float],
    score: Score,
    *,
    w_nu: float = 0.25,
    w_omega: float = 0.75,
    max_knots: int = 64,
    replace_knots: bool = True,
) -> tuple[GainSchedule, ScheduleCheck, list[float], list[float]]:
    """Check the schedule at each payload against every fixed set (each held at every payload), and where it
    loses put a knot there with the best fixed set's gains (the worst loss first, one at a time, since a knot
    changes the interpolation on both sides), until it loses nowhere or has max_knots knots. At a payload
    that is a knot already the knot's set is replaced, unless replace_knots is false (J normalised over
    this comparison, not over the grid a knot was tuned on, can rank another set first even there).

    Interpolated gains between knots are not a tuned set: the flat basins around the optima (paper §4.2)
    make them good mostly, not always. Each payload becomes a knot at most once, holding its best set, so
    this ends. Returns (schedule, its check, payloads of added knots, payloads of replaced knots)."""
    payloads = np.asarray(payloads_kg, dtype=float)
    count = len(fixed)
    if count == 0:
        raise ParameterError("fixed", "needs at least one fixed gain set to compare with")
    nu_f, om_f = score([g for _ in payloads for g in fixed], np.repeat(payloads, count))
    nu_f, om_f = nu_f.reshape(payloads.size, count), om_f.reshape(payloads.size, count)
    gains_at = [schedule.at(float(m)) for m in payloads]
    nu_s, om_s = score(gains_at, payloads)
    nu_s, om_s = np.array(nu_s, dtype=float), np.array(om_s, dtype=float)
    added: list[float] = []
    replaced: list[float] = []
    while True:
        j = _j(np.column_stack([nu_s, nu_f]), np.column_stack([om_s, om_f]), w_nu, w_omega)
        j_s, j_f = j[:, 0], j[:, 1:]
        best = np.argmin(j_f, axis=1)
        j_best = j_f[np.arange(payloads.size), best]
        check = ScheduleCheck(
            tuple(map(float, payloads)), tuple(map(float, j_s)), tuple(map(float, j_best)), tuple(map(int, best))
        )
        loss = j_s - j_best
        if not replace_knots:  # a knot keeps the set it was given
            loss = np.where([float(m) in schedule.payloads_kg for m in payloads], -np.inf, loss)
        worst = int(np.argmax(loss))
        m = float(payloads[worst])
        knot = m in schedule.payloads_kg
        if not loss[worst] > 0 or (len(schedule.payloads_kg) >= max_knots and not knot):
            return schedule, check, added, replaced
        i = int(np.searchsorted(schedule.payloads_kg, m))
        winner = fixed[int(best[worst])]
        if knot:
            schedule = dataclasses.replace(schedule, gains=(*schedule.gains[:i], winner, *schedule.gains[i + 1 :]))
            replaced.append(m)
        else:
            schedule = dataclasses.replace(
                schedule,
                payloads_kg=(*schedule.payloads_kg[:i], m, *schedule.payloads_kg[i:]),
                gains=(*schedule.gains[:i], winner, *schedule.gains[i:]),
            )
            added.append(m)
        new_at = [schedule.at(float(p)) for p in payloads]
        changed = [k for k in range(payloads.size) if new_at[k] != gains_at[k]]
        gains_at = new_at
        if changed:
            nu_c, om_c = score([gains_at[k] for k in changed], payloads[changed])
            nu_s[changed], om_s[changed] = nu_c, om_c
