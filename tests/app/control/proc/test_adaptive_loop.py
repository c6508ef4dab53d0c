"""The payload estimate and the gain schedule inside the control loop, tick by tick: a person heavier than
the operator typed, a schedule that follows the payload."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.control.shared.safety import State
from pamcore.controllers import make_controller
from pamcore.gain_schedule import GainSchedule
from pamcore.trajectory import lift_hold_return
from tests.app.control.proc.test_safety import Bench

LIFT = lift_hold_return()  # rest 5 s, lift 5 s, hold 5 s, return 5 s, final rest 5 s
HOLD_START_S = 10.0


def lift_with(true_kg: float, typed_kg: float, controller: str = "ff+pid", **start: object) -> Bench:
    bench = Bench()
    bench.step(20)
    bench.step(commands=[c.StartRun(1, LIFT, controller, {}, typed_kg, "op", **start)])  # type: ignore[arg-type]
    bench.driver.rig.settle(bench.driver.rig.theta, true_kg)  # the person is heavier than typed
    bench.step(round(LIFT.duration_s / 1e-3) + 5)
    assert bench.state == State.IDLE, bench.loop.supervisor.reason
    return bench


def run_rows(bench: Bench) -> np.ndarray:
    return np.array([r for r in bench.rows if r[INDEX["run_id"]] == 1])


def test_the_estimate_finds_the_real_payload_in_the_hold_and_feeding_it_lowers_the_error():
    # it reads about 1.5 kg high here: the simulated plant pulls 5 % less than the model the estimate uses
    # (with ff+fuzzy, fed, it settles 2.7 kg high)
    typed = lift_with(34.0, 0.0)
    fed = lift_with(34.0, 0.0, feed_estimate=True)
    rows = run_rows(fed)
    t = (rows[:, INDEX["tick"]] - rows[0, INDEX["tick"]]) * 1e-3
    at = np.argmin(np.abs(t - (HOLD_START_S + 3.0)))
    assert rows[at, INDEX["payload_estimate_kg"]] == pytest.approx(34.0, abs=2.0)  # 3 s into the hold
    end_of_hold = np.argmin(np.abs(t - (HOLD_START_S + 4.9)))
    assert rows[end_of_hold, INDEX["payload_model_kg"]] > 20.0  # the model is told it (ramped in, not stepped)

    def rms(bench: Bench) -> float:
        r = run_rows(bench)
        return float(np.sqrt(np.mean(np.degrees(r[:, INDEX["theta_d"]] - r[:, INDEX["theta"]]) ** 2)))

    assert rms(fed) < rms(typed)
    assert fed.events("payload_estimate_used") and not typed.events("payload_estimate_used")
    assert np.all(run_rows(typed)[:, INDEX["payload_model_kg"]] == 0.0)  # not fed: the typed payload stays


def test_a_schedule_moves_the_gains_bumplessly_as_the_estimate_comes_in():
    base = make_controller("ff+fuzzy").gains
    light, heavy = base, type(base)(**{**base.__dict__, "h": 0.9})
    schedule = GainSchedule(payloads_kg=(0.0, 45.0), gains=(light, heavy), slew_s=0.5)
    bench = lift_with(34.0, 0.0, "ff+fuzzy", feed_estimate=True, schedule=schedule)
    moves = bench.events("schedule_move") + bench.events("schedule_settled")
    assert moves, "the schedule never moved"
    expected_h = 0.7 + (0.9 - 0.7) * 34.0 / 45.0
    assert bench.loop.controller.gains.h == pytest.approx(expected_h, abs=0.02)
    rows = run_rows(bench)
    t = (rows[:, INDEX["tick"]] - rows[0, INDEX["tick"]]) * 1e-3
    moved = [(e.tick - rows[0, INDEX["tick"]]) * 1e-3 for e in moves]
    u = rows[:, INDEX["u"]]
    # where the gains moved (as the estimate came in), the valve command did not jump
    around = np.zeros(len(t), dtype=bool)
    for at in moved:
        around |= np.abs(t - at) < 0.05
    assert np.max(np.abs(np.diff(u))[around[1:]]) < 0.05
    assert math.isfinite(float(u[-1]))
