"""Fig 15: feedforward against feedback alone."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
    Claim,
    _claim,
    _phase,
    grade,
    register,
)
from app.report.study import (
    Study,
)


@register
def fig15_all_stages(s: Study) -> Claim:
    phases = ("lift", "hold", "return", "final_rest")
    pairs = (("ff+pid", "pid"), ("ff+fuzzy", "fuzzy"))
    wins = {
        f"{ff} {ph}": _phase(s.get(s.rig_plant, ff, 11.0), ph) < _phase(s.get(s.rig_plant, fb, 11.0), ph)
        for ff, fb in pairs
        for ph in phases
    }
    lost = [name for name, won in wins.items() if not won]
    n_won = len(wins) - len(lost)
    return _claim(
        "fig15.all_stages",
        "Fig 15",
        s.rig_plant,
        '§5.3: "the feedforward term increases accuracy in all stages of the response"',
        "phase RMS of ff+pid vs pid and ff+fuzzy vs fuzzy over lift, hold, return and final rest: yes if "
        "feedforward is better in all 8; partly in 6",
        f"better in {n_won} of 8" + (f" (not: {', '.join(lost)})" if lost else ""),
        grade(n_won == 8, n_won >= 6),
        "at 11 kg the rest and early-lift pressures lie inside rig-like's low-pressure deficit, where the "
        "feedforward's nominal model asks for too little pressure, so in some stages the feedback alone does better.",
    )


@register
def fig15_less_oscillation(s: Study) -> Claim:
    ffpid, pid = (
        s.get(s.rig_plant, "ff+pid", 11.0).metrics.overall.omega,
        s.get(s.rig_plant, "pid", 11.0).metrics.overall.omega,
    )
    return _claim(
        "fig15.less_oscillation",
        "Fig 15",
        s.rig_plant,
        '§5.3: "Feedforward with PID control also decreases oscillation in comparison to PID control alone"',
        "yes if ω of ff+pid is below ω of PID at 11 kg",
        f"ω ff+pid {ffpid:.3f}, PID {pid:.3f}",
        grade(ffpid < pid),
        "with k_P = 5 ff+PID hunts at hold on rig-like (docs/model.md §2.3), more than PID alone with k_P = 1.4; the "
        "damping b that sets this is an assumption.",
    )


@register
def fig15_ff_beats_feedback(s: Study) -> Claim:
    rows = []
    ok = []
    for p in (11.0, 23.0, 45.0):
        rms = {
            c: s.get(s.rig_plant, c, p).metrics.overall.rms_error_deg for c in ("pid", "fuzzy", "ff+pid", "ff+fuzzy")
        }
        ok.append(max(rms["ff+pid"], rms["ff+fuzzy"]) < min(rms["pid"], rms["fuzzy"]))
        rows.append(f"{p:g} kg: " + ", ".join(f"{c} {v:.2f}°" for c, v in rms.items()))
    return _claim(
        "fig15.ff_beats_feedback",
        "Fig 15",
        s.rig_plant,
        '§6: "To improve closed-loop performance, model-based feedforward control augmented with output feedback was '
        "implemented. This approach was shown to produce smooth and precise motions with low error for varying "
        'payloads"',
        "yes if both feedforward controllers have a lower RMS error than both feedback ones at 11, 23 and "
        "45 kg; partly at two of them",
        "; ".join(rows),
        grade(all(ok), sum(ok) >= 2),
        "at that payload one feedforward controller loses at the rest angles, where the model is poor.",
    )


def _half_rise_delay_s(
    t: np.ndarray, desired: np.ndarray, actual: np.ndarray, lift_start_s: float, hold_end_s: float
) -> float:
    """How much later than the desired signal the actual one first crosses half-way between its own rest
    value and its own value at the end of the hold, after the lift starts [s]: an offset cannot fake it."""
    after = t >= lift_start_s
    rest, end = t < lift_start_s, (t >= hold_end_s - 1.0) & (t < hold_end_s)

    def crossing(x: np.ndarray) -> float:
        half = 0.5 * (float(np.mean(x[rest])) + float(np.mean(x[end])))
        hit = np.flatnonzero(after & (x >= half))
        return float(t[hit[0]]) if hit.size else float(t[-1])

    return crossing(actual) - crossing(desired)


@register
def fig15_pressure_delay_small(s: Study) -> Claim:
    r = s.get(s.rig_plant, "ff+pid", 11.0)
    res = r.result
    start, end = res.trajectory.phase("lift").start_s, res.trajectory.phase("hold").end_s
    p_delay = _half_rise_delay_s(res.t, res.pressure_desired, res.pressure_measured, start, end)
    a_delay = _half_rise_delay_s(res.t, res.theta_desired, res.theta_measured, start, end)
    return _claim(
        "fig15.pressure_delay_small",
        "Fig 15",
        s.rig_plant,
        '§5.3: "While there is a large time delay in joint angle, there is significantly less time delay in achieving '
        'desired pressure"',
        "delay of the half-way crossing on the lift, P behind P_d and θ behind θ_d: yes if the pressure's "
        "is 0 to half the angle's and the angle's at least 0.05 s (a delay to compare); partly if the pressure's "
        "is smaller in size",
        f"pressure {p_delay:.3f} s, angle {a_delay:.3f} s",
        grade(0.0 <= p_delay <= 0.5 * a_delay and a_delay >= 0.05, abs(p_delay) < abs(a_delay)),
        "a negative delay is a lead: the PID's output adds to the feedforward's, so the measured pressure runs "
        "ahead of the desired one, and the angle with it; there is no angle delay for the pressure's to be small "
        "against.",
    )


@register
def fig15_pressure_no_overshoot(s: Study) -> Claim:
    r = s.get(s.rig_plant, "ff+pid", 11.0)
    res = r.result
    hold = res.trajectory.phase("hold")
    rest = res.t < res.trajectory.phase("lift").start_s
    in_hold = (res.t >= hold.start_s) & (res.t < hold.end_s)
    last = (res.t >= hold.end_s - 1.0) & (res.t < hold.end_s)
    final, start = float(np.mean(res.pressure_measured[last])), float(np.mean(res.pressure_measured[rest]))
    over = (float(np.max(res.pressure_measured[in_hold])) - final) / (final - start)
    return _claim(
        "fig15.pressure_no_overshoot",
        "Fig 15",
        s.rig_plant,
        '§5.3: "the convergence of actual and predicted pressure occurs smoothly and without overshoot"',
        "largest measured pressure in the hold above its mean over the hold's last second, as a fraction of the "
        "rise from rest: yes if at most 5 %; partly at most 15 %",
        f"{over:.1%} of the {(final - start) / 1e3:.0f} kPa rise",
        grade(over <= 0.05, over <= 0.15),
        "the feedback's hunting at hold (fig10.hold_converges) swings the pressure past its final value.",
    )
