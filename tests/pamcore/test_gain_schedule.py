import math

import numpy as np
import pytest

from pamcore.controllers import make_controller
from pamcore.controllers.base import Measurement, Reference
from pamcore.controllers.gains import FuzzyGains, PIDGains
from pamcore.gain_schedule import GainSchedule, GainScheduler, refine_schedule
from pamcore.params import ParameterError

SCHEDULE = GainSchedule(
    payloads_kg=(11.0, 23.0, 45.0),
    gains=(PIDGains(k_p=1.2, k_i=4.0), PIDGains(k_p=1.4, k_i=2.5), PIDGains(k_p=1.0, k_i=2.0, integral_limit_v=0.3)),
)


def test_interpolation_between_knots_and_held_beyond():
    assert SCHEDULE.at(0.0) == SCHEDULE.gains[0] and SCHEDULE.at(50.0) == SCHEDULE.gains[2]
    mid = SCHEDULE.at(17.0)
    assert mid.k_p == pytest.approx(1.3) and mid.k_i == pytest.approx(3.25)
    at34 = SCHEDULE.at(34.0)
    assert at34.k_p == pytest.approx(1.2) and at34.k_i == pytest.approx(2.25)
    # a gain that is off (inf) at one neighbour takes the nearer knot's value
    assert SCHEDULE.at(30.0).integral_limit_v == math.inf and SCHEDULE.at(40.0).integral_limit_v == 0.3
    assert SCHEDULE.at(23.0) == SCHEDULE.gains[1]


def test_bad_schedules_are_refused():
    with pytest.raises(ParameterError, match="increase"):
        GainSchedule(payloads_kg=(23.0, 11.0), gains=(PIDGains(), PIDGains()))
    with pytest.raises(ParameterError, match="one controller"):
        GainSchedule(payloads_kg=(11.0, 23.0), gains=(PIDGains(), FuzzyGains()))
    with pytest.raises(ParameterError, match="one gain set per payload"):
        GainSchedule(payloads_kg=(11.0,), gains=(PIDGains(), PIDGains()))


def test_scheduler_slews_first_order_reports_move_and_settle():
    s = GainScheduler(SCHEDULE)
    assert s.start_at(23.0) == SCHEDULE.gains[1]
    dt, tau = 1e-3, SCHEDULE.slew_s
    events, handed = [], []
    kp = []
    for _ in range(int(8 * tau / dt)):
        gains, event = s.step(34.0, dt)
        if event:
            events.append(event["kind"])
        if gains is not None:
            handed.append(gains)
        kp.append(s.applied["k_p"])
    assert events == ["schedule_move", "schedule_settled"]
    # first order: after one time constant 1 - 1/e of the way (the discrete filter dt/(tau+dt))
    alpha = dt / (tau + dt)
    expected = 1.4 + (1.2 - 1.4) * (1 - (1 - alpha) ** 1000)
    assert kp[999] == pytest.approx(expected, rel=1e-9)
    assert handed[-1] == SCHEDULE.at(34.0)
    # handed in small steps, never a jump of more than step_fraction of the gain's scale
    steps = np.abs(np.diff([g.k_p for g in handed]))
    assert steps.max() <= 2 * SCHEDULE.step_fraction * 1.4 and 10 < len(handed) < 1000


def test_a_scheduled_change_is_bumpless_for_pid():
    fast = {"output_cutoff_hz": 500.0}  # next to no output filter: a jump would show
    schedule = GainSchedule(
        payloads_kg=(11.0, 23.0), gains=(PIDGains(k_p=0.6, k_i=2.5, **fast), PIDGains(k_p=1.4, k_i=2.5, **fast))
    )
    ref, meas = Reference(0.6), Measurement(0.5, 3e5)

    def largest_jump(apply) -> float:
        c = make_controller("pid", {"k_p": 1.4, "k_i": 2.5, **fast})
        s = GainScheduler(schedule)
        c.set_gains(s.start_at(23.0))
        outputs = []
        for _ in range(3000):
            gains, _ = s.step(11.0, 1e-3)
            if gains is not None:
                apply(c, gains)
            outputs.append(c.update(0.0, 1e-3, ref, meas).u)
        return float(np.max(np.abs(np.diff(outputs[20:]))))  # after the output filter has risen

    from pamcore.controllers.gains import pack

    def raw(c, gains):  # the gain vector written without the bumpless absorption
        c.gains, c.gain_vector = gains, pack(gains)

    slope = 2.5 * 0.1 * 1e-3  # the integral's own change per tick
    assert largest_jump(lambda c, g: c.set_gains(g)) < 1.05 * slope
    assert largest_jump(raw) > 1.25 * slope  # slewing alone keeps even this small; the absorption removes the rest


def _curved_score(gains, payloads):
    """nu, omega of a plant whose best k_p is 1 + (m / 45)^2: tracking worsens with the distance from it,
    so straight interpolation between knots at 0 and 45 kg misses the curve in the middle."""
    kp = np.array([g.k_p for g in gains])
    best = 1.0 + (np.asarray(payloads) / 45.0) ** 2
    return 1.0 + (kp - best) ** 2, 1.0 + 0.5 * (kp - best) ** 2


def test_refining_adds_knots_where_the_schedule_loses_to_a_fixed_set():
    schedule = GainSchedule(payloads_kg=(0.0, 45.0), gains=(PIDGains(k_p=1.0), PIDGains(k_p=2.0)))
    fixed = [PIDGains(k_p=1.0), PIDGains(k_p=1.25), PIDGains(k_p=2.0)]  # 1.25 is best near 22.5 kg
    payloads = [float(m) for m in range(46)]
    _, before, added, replaced = refine_schedule(schedule, fixed, payloads, _curved_score, max_knots=2)
    assert added == [] and before.losses_kg and set(before.losses_kg) < set(range(1, 45))
    refined, check, added, replaced = refine_schedule(schedule, fixed, payloads, _curved_score)
    assert check.at_least_as_good and added and replaced == []
    worst = max(range(46), key=lambda k: before.j_scheduled[k] - before.j_best_fixed[k])
    assert added[0] == payloads[worst] and set(added) <= set(range(1, 45))  # the worst loss first
    # the check is what the score says: at each payload the schedule's J against every fixed set's, eq 18
    for m in payloads:
        sets = [refined.at(m), *fixed]
        nu, omega = _curved_score(sets, np.full(len(sets), m))
        j = 0.25 * nu / nu.min() + 0.75 * omega / omega.min()
        assert j[0] <= j[1:].min() + 1e-12, m
    # and it stops at max_knots, saying where it still loses
    capped, still, added, _ = refine_schedule(schedule, fixed, payloads, _curved_score, max_knots=3)
    assert len(capped.payloads_kg) == 3 and len(added) == 1 and not still.at_least_as_good


def test_a_losing_knot_takes_the_better_fixed_set():
    schedule = GainSchedule(
        payloads_kg=(0.0, 22.0, 45.0), gains=(PIDGains(k_p=1.0), PIDGains(k_p=3.0), PIDGains(k_p=2.0))
    )
    fixed = [PIDGains(k_p=1.0), PIDGains(k_p=1.25), PIDGains(k_p=2.0)]
    refined, check, _, replaced = refine_schedule(schedule, fixed, [float(m) for m in range(46)], _curved_score)
    assert 22.0 in replaced and refined.at(22.0).k_p == 1.25 and check.at_least_as_good
