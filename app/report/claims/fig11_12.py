"""Figs 11-12: fuzzy alone, and fuzzy against PID."""

from __future__ import annotations

from itertools import combinations

import numpy as np

from app.report.claims._base import (
    Claim,
    _claim,
    _fmt_list,
    _pid,
    grade,
    register,
)
from app.report.study import (
    EXPERIMENT_PAYLOADS,
    Run,
    Study,
)
from pamcore.metrics import CURVATURE_CUTOFF_HZ, smooth


def _fuzzy(s: Study) -> list[Run]:
    return [s.get(s.rig_plant, "fuzzy", p) for p in EXPERIMENT_PAYLOADS]


@register
def fig11_similar_shape(s: Study) -> Claim:
    runs = _fuzzy(s)
    diffs = [
        float(np.degrees(np.sqrt(np.mean((a.result.theta_measured - b.result.theta_measured) ** 2))))
        for a, b in combinations(runs, 2)
    ]
    return _claim(
        "fig11.similar_shape",
        "Fig 11",
        s.rig_plant,
        '§5.1.3: "All three joint angle trajectories are similar in shape"',
        "yes if the RMS difference between any two of the three angle traces is below 3°; partly below 5°",
        "pairwise RMS difference " + _fmt_list(diffs, "°"),
        grade(max(diffs) < 3.0, max(diffs) < 5.0),
        "the lighter payloads rise earlier: the fuzzy gains act alike but the plant's start does not.",
    )


@register
def fig11_no_overshoot(s: Study) -> Claim:
    worst = max(max(r.metrics.overall.overshoot_deg, r.metrics.overall.undershoot_deg) for r in _fuzzy(s))
    return _claim(
        "fig11.no_overshoot",
        "Fig 11",
        s.rig_plant,
        '§5.1.3: "There is no overshoot"',
        "yes if no fuzzy run goes more than 0.5° above the hold or below the rest angle; partly 1.5°",
        f"largest over- or undershoot {worst:.2f}°",
        grade(worst < 0.5, worst < 1.5),
        "with the ±2.5 output universe (docs/model.md §7; the paper does not print it) the fuzzy output "
        "carries the arm "
        "about a degree past the hold angle.",
    )


@register
def fig11_short_of_hold(s: Study) -> Claim:
    ss = [r.metrics.phases["hold"].steady_state_error_deg for r in _fuzzy(s)]
    inside = [0.3 <= v <= 5.0 for v in ss]
    return _claim(
        "fig11.short_of_hold",
        "Fig 11",
        s.rig_plant,
        '§5.1.3: "the arm, while close, does not quite reach the desired hold angle"',
        "yes if the error over the last second of the hold is 0.3-5° short of the hold angle at all three "
        "payloads; partly at one or two",
        "hold error " + _fmt_list(ss, "°"),
        grade(all(inside), any(inside)),
        "the fuzzy arm ends the hold above the hold angle, not short of it: with the ±2.5 output universe "
        "(docs/model.md §7) its output is strong enough to overshoot where the paper's stopped short.",
    )


@register
def fig11_better_than_pid(s: Study) -> Claim:
    fz = [r.metrics.overall.rms_error_deg for r in _fuzzy(s)]
    pid = [r.metrics.overall.rms_error_deg for r in _pid(s)]
    better = [f < p for f, p in zip(fz, pid, strict=True)]
    return _claim(
        "fig11.better_than_pid",
        "Fig 11",
        s.rig_plant,
        '§5.1.3: "making the closed-loop tracking appear better overall with the fuzzy controller than the PID '
        'controller"',
        "yes if fuzzy's RMS error over 25 s is below PID's at 11, 23 and 34 kg; partly at one or two",
        f"RMS fuzzy {_fmt_list(fz, '°')} vs PID {_fmt_list(pid, '°')}",
        grade(all(better), any(better)),
        "at the heavier payloads the fuzzy arm's slow return (its vent command stays small near the reference, with "
        "no integral to grow it) costs more RMS error than PID's undershoot.",
    )


def _peak_speed(r: Run, phase: str) -> float:
    """Largest |dθ/dt| [deg/s] of the smoothed measured angle over a phase."""
    res = r.result
    theta = smooth(res.theta_measured, res.dt, CURVATURE_CUTOFF_HZ)
    ph = res.trajectory.phase(phase)
    window = (res.t >= ph.start_s) & (res.t < ph.end_s)
    return float(np.degrees(np.max(np.abs(np.gradient(theta, res.t)[window]))))


@register
def fig11_gradual_return(s: Study) -> Claim:
    fz = [_peak_speed(r, "return") for r in _fuzzy(s)]
    pid = [_peak_speed(r, "return") for r in _pid(s)]
    slower = [f < p for f, p in zip(fz, pid, strict=True)]
    return _claim(
        "fig11.gradual_return",
        "Fig 11",
        s.rig_plant,
        '§5.1.3: "more gradual movement during the return stage"',
        "yes if fuzzy's peak angular speed in the return phase is below PID's at 11, 23 and 34 kg; partly at one "
        "or two",
        f"peak return speed fuzzy {_fmt_list(fz, ' °/s', 1)} vs PID {_fmt_list(pid, ' °/s', 1)}",
        grade(all(slower), any(slower)),
        "PID's return is no faster than fuzzy's here: its integral does not hold the arm up and then release it.",
    )


def _lift_oscillation(r: Run) -> tuple[float, float]:
    """(amplitude [deg], frequency [Hz]) of the detrended error of the smoothed measured angle over the
    lift's middle 4 s (the first second, before the arm moves, left out)."""
    res = r.result
    ph = res.trajectory.phase("lift")
    window = (res.t >= ph.start_s + 1.0) & (res.t < ph.end_s)
    t = res.t[window]
    e = np.degrees(res.theta_desired - smooth(res.theta_measured, res.dt, CURVATURE_CUTOFF_HZ))[window]
    e = e - np.polyval(np.polyfit(t, e, 1), t)
    crossings = int(np.count_nonzero(np.diff(np.signbit(e))))
    return float(np.ptp(e) / 2.0), crossings / (2.0 * float(t[-1] - t[0]))


@register
def fig11_lift_oscillation(s: Study) -> Claim:
    found = [_lift_oscillation(r) for r in _fuzzy(s)]
    ok = [a >= 0.25 and 0.2 <= f <= 2.0 for a, f in found]
    return _claim(
        "fig11.lift_oscillation",
        "Fig 11",
        s.rig_plant,
        '§5.1.3: "There is some undesirable low-frequency oscillation during the lift stage"',
        "detrended error of the smoothed angle over the lift's last 4 s: yes if its amplitude is at least 0.25° at "
        "0.2-2 Hz (zero crossings) at 11, 23 and 34 kg; partly at one or two",
        "amplitude, frequency " + "; ".join(f"{a:.2f}° at {f:.2f} Hz" for a, f in found),
        grade(all(ok), any(ok)),
        "the model's fuzzy lift is a smooth ramp with no swing: the payload hangs as a point mass at the tip.",
    )


@register
def fig12_fuzzy_lag(s: Study) -> Claim:
    lags = [r.metrics.overall.lag_s for r in _fuzzy(s)]
    return _claim(
        "fig12.fuzzy_lag",
        "Fig 12",
        s.rig_plant,
        '§5.1.3: "The consistent lag of about 0.75 s in each fuzzy control case"',
        "lift-phase lag (−1…+3 s search): yes if 0.5-1.0 s at 11, 23 and 34 kg; partly 0.3-1.3 s",
        "lift lag " + _fmt_list(lags, " s"),
        grade(all(0.5 <= v <= 1.0 for v in lags), all(0.3 <= v <= 1.3 for v in lags)),
        "with the ±2.5 output universe (docs/model.md §7) the fuzzy controller opens the valve further than "
        "the paper's "
        "did; the universe and the valve's small-opening table are not given by the paper.",
    )


@register
def fig12_fuzzy_lags_more(s: Study) -> Claim:
    fz, pid = (
        s.get(s.rig_plant, "fuzzy", 23.0).metrics.overall.lag_s,
        s.get(s.rig_plant, "pid", 23.0).metrics.overall.lag_s,
    )
    return _claim(
        "fig12.fuzzy_lags_more",
        "Fig 12",
        s.rig_plant,
        '§5.1.3: "The fuzzy controller lags during the lift stage more than with PID"',
        "yes if fuzzy's lift lag exceeds PID's by at least 0.1 s; partly if it exceeds it",
        f"lift lag fuzzy {fz:.2f} s, PID {pid:.2f} s",
        grade(fz - pid >= 0.1, fz > pid),
        "with h = 0.65 and the ±2.5 universe the fuzzy output opens the valve about as fast as PID.",
    )


@register
def fig12_pid_slow_return(s: Study) -> Claim:
    fz = s.get(s.rig_plant, "fuzzy", 23.0).metrics.phases["return"].lag_s
    pid = s.get(s.rig_plant, "pid", 23.0).metrics.phases["return"].lag_s
    return _claim(
        "fig12.pid_slow_return",
        "Fig 12",
        s.rig_plant,
        '§5.1.3: "PID generally reacts more slowly to the return stage (mainly due to integrator windup)"',
        "yes if PID's return-phase lag exceeds fuzzy's at 23 kg by at least 0.1 s; partly if it exceeds it",
        f"return lag PID {pid:.2f} s, fuzzy {fz:.2f} s",
        grade(pid - fz >= 0.1, pid > fz),
        "in this model the PID's integral is what opens the vent on the return (bounding it slows the return, see "
        "fig10.return_windup), while the fuzzy output, with no integral, vents slowly near the reference.",
    )


@register
def fig12_fuzzy_oscillates_more(s: Study) -> Claim:
    fz = s.get(s.rig_plant, "fuzzy", 23.0).metrics.phases["lift"].omega
    pid = s.get(s.rig_plant, "pid", 23.0).metrics.phases["lift"].omega
    return _claim(
        "fig12.fuzzy_oscillates_more",
        "Fig 12",
        s.rig_plant,
        '§5.1.3: "In lifting the payload, fuzzy control produces more oscillation"',
        "yes if fuzzy's lift-phase ω (on the smoothed measured angle) exceeds PID's at 23 kg",
        f"lift ω fuzzy {fz:.3f}, PID {pid:.3f}",
        grade(fz > pid),
        "the model's fuzzy lift is smoother than PID's: the payload swing the paper names is not modelled (a point "
        "mass at the tip).",
    )


@register
def fig12_pid_overshoot_persists(s: Study) -> Claim:
    r = s.get(s.rig_plant, "pid", 23.0)
    over = r.metrics.overall.overshoot_deg
    end_of_hold = r.metrics.phases["hold"].steady_state_error_deg
    return _claim(
        "fig12.pid_overshoot_persists",
        "Fig 12",
        s.rig_plant,
        '§5.1.3: "the overshoot seen with the PID controller does not self-correct until after the return stage has '
        'begun"',
        "yes if PID at 23 kg goes more than 0.5° above the hold angle and is still more than 0.3° above it over "
        "the last second of the hold; partly if only the first",
        f"overshoot {over:.2f}°, error at the end of the hold {end_of_hold:.2f}° (negative: above)",
        grade(over > 0.5 and end_of_hold < -0.3, over > 0.5),
        "the model's PID overshoots but then hunts below the hold angle within the hold: the rig's stick-slip and "
        "hysteresis, which hold an overshoot in place, are milder in the model.",
    )
