"""Figs 6-7: ff + fuzzy and ff + PID on the simulation plant."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
    Claim,
    _claim,
    _fmt_list,
    _hold_pressure_kpa,
    _phase,
    _pressure_following,
    grade,
    register,
)
from app.report.study import (
    FIG6_FF_FUZZY,
    FIG7_FF_PID,
    SIMULATION_PAYLOADS,
    Run,
    Study,
)
from pamcore.metrics import CURVATURE_CUTOFF_HZ, smooth


def _fig6(s: Study) -> list[Run]:
    return [s.get(s.sim_plant, "ff+fuzzy", p, FIG6_FF_FUZZY) for p in SIMULATION_PAYLOADS]


def _fig7(s: Study) -> list[Run]:
    return [s.get(s.sim_plant, "ff+pid", p, FIG7_FF_PID) for p in SIMULATION_PAYLOADS]


@register
def fig6_tracks(s: Study) -> Claim:
    rms = [r.metrics.overall.rms_error_deg for r in _fig6(s)]
    return _claim(
        "fig06.tracks",
        "Fig 6",
        s.sim_plant,
        '§4.2: "both the reference trajectory and pressure are closely followed in all three cases"',
        "yes if the RMS error over 25 s is below 3° at 11, 23 and 45 kg; partly below 5°",
        "RMS " + _fmt_list(rms, "°"),
        grade(max(rms) < 3.0, max(rms) < 5.0),
        "the lift at 45 kg is flow-limited: the valve cannot fill the muscles as fast as the ramp needs.",
    )


@register
def fig6_pressure_followed(s: Study) -> Claim:
    frac = [_pressure_following(r) for r in _fig6(s)]
    return _claim(
        "fig06.pressure_followed",
        "Fig 6",
        s.sim_plant,
        '§4.2: "both the reference trajectory and pressure are closely followed in all three cases"',
        "yes if the RMS of measured minus desired pressure is at most 10 % of the peak desired pressure at "
        "every payload; partly at most 20 %",
        "RMS(P − P_d) / max P_d = " + ", ".join(f"{v:.1%}" for v in frac),
        grade(max(frac) <= 0.10, max(frac) <= 0.20),
        "at the low rest pressures the plant's force deficit makes the feedback hold a pressure the model does not.",
    )


@register
def fig6_pressure_grows(s: Study) -> Claim:
    kpa = [_hold_pressure_kpa(r) for r in _fig6(s)]
    return _claim(
        "fig06.pressure_grows",
        "Fig 6",
        s.sim_plant,
        '§4.2: "larger payloads require higher pressure to achieve the maximum angle"',
        "yes if the mean pressure over the last 2 s of the hold rises strictly with payload (11 < 23 < 45 kg)",
        "hold pressure " + _fmt_list(kpa, " kPa", 0),
        grade(bool(np.all(np.diff(kpa) > 0))),
        "the closed loop does not reach the hold angle at the heavier payload.",
    )


@register
def fig6_lift_error_grows(s: Study) -> Claim:
    lift = [_phase(r, "lift") for r in _fig6(s)]
    grows = bool(np.all(np.diff(lift) > 0))
    return _claim(
        "fig06.lift_error_grows",
        "Fig 6",
        s.sim_plant,
        '§4.2: "Error during the lift ramp is seen to increase with increasing payload"',
        "yes if the lift-phase RMS error rises strictly 11 < 23 < 45 kg and by more than 0.5° from 11 to 45 kg; "
        "partly if it only rises",
        "lift RMS " + _fmt_list(lift, "°"),
        grade(grows and lift[-1] - lift[0] > 0.5, grows),
        "at 11 kg the lift starts from a pressure deep in paper-sim's low-pressure deficit (docs/model.md §2.1), which "
        "delays it; the paper's simulation mismatched only force, friction and inertia (its §4.2).",
    )


@register
def fig7_return_error(s: Study) -> Claim:
    fuzzy = [_phase(r, "return") for r in _fig6(s)]
    pid = [_phase(r, "return") for r in _fig7(s)]
    more = [p > f for p, f in zip(pid, fuzzy, strict=True)]
    slight = all(p < 2.0 * f for p, f in zip(pid, fuzzy, strict=True))
    return _claim(
        "fig07.return_error",
        "Fig 7",
        s.sim_plant,
        '§4.2: "Operation is similar to feedforward control with fuzzy feedback; however, there is slightly increased '
        'error in the return stage"',
        "yes if the return-phase RMS of ff + PID exceeds that of ff + fuzzy at all three payloads, by less than 2×; "
        "partly if it exceeds it at two",
        f"return RMS ff+pid {_fmt_list(pid, '°')} vs ff+fuzzy {_fmt_list(fuzzy, '°')}",
        grade(all(more) and slight, sum(more) >= 2),
        "at 23 and 45 kg the PID's k_P = 5 vents faster on the return than the fuzzy output does, and its integral "
        "holds little at the end of the hold, so the windup the paper blames does not build up in this model.",
    )


@register
def fig67_no_overshoot(s: Study) -> Claim:
    runs = _fig6(s) + _fig7(s)
    worst = max(max(r.metrics.overall.overshoot_deg, r.metrics.overall.undershoot_deg) for r in runs)
    return _claim(
        "fig06_07.no_overshoot",
        "Figs 6-7",
        s.sim_plant,
        '§4.2: "In both trials, the operation of the model-based controller is smooth and accurate across a large '
        'range of payloads and no overshoot is present"',
        "yes if no run of Figs 6-7 goes more than 1° above the hold angle or below the rest angle; partly 2°",
        f"largest over- or undershoot {worst:.2f}°",
        grade(worst < 1.0, worst < 2.0),
        "at k_M = 1.0 the feedforward drives the pressure to the model's rest pressure, which inside paper-sim's "
        "low-pressure deficit (docs/model.md §2.1, not in the paper's simulation) no longer holds the arm: it sinks "
        "below the rest angle.",
    )


def _counter_motion_deg(r: Run) -> float:
    """The largest move against the ramp's direction in the lift or the return, on the 5-Hz smoothed
    measured angle [deg]: 0 for a response that never turns back on a ramp."""
    res = r.result
    theta = np.degrees(smooth(res.theta_measured, res.dt, CURVATURE_CUTOFF_HZ))
    worst = 0.0
    for name, sign in (("lift", 1.0), ("return", -1.0)):
        ph = res.trajectory.phase(name)
        x = sign * theta[(res.t >= ph.start_s) & (res.t < ph.end_s)]
        worst = max(worst, float(np.max(np.maximum.accumulate(x) - x)))
    return worst


@register
def fig67_smooth(s: Study) -> Claim:
    back = [_counter_motion_deg(r) for r in _fig6(s) + _fig7(s)]
    return _claim(
        "fig06_07.smooth",
        "Figs 6-7",
        s.sim_plant,
        '§4.2: "In both trials, the operation of the model-based controller is smooth"',
        "yes if no run of Figs 6-7 moves back against its ramp (lift or return) by more than 0.3° on the smoothed "
        "measured angle; partly 1°",
        "largest counter-motion ff+fuzzy " + _fmt_list(back[:3], "°") + "; ff+pid " + _fmt_list(back[3:], "°"),
        grade(max(back) <= 0.3, max(back) <= 1.0),
        "the arm stalls and slips back on a ramp: the valve's small-opening table and the low-pressure deficit "
        "make the pressure lag, then catch up.",
    )
