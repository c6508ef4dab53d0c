"""The paper's claims of §4-5, one row each: its words, our figure, a criterion stated before the number,
and a verdict of yes / partly / no. Every row that is not "yes" says why.

A criterion is fixed here, in code, before any run: the report prints it beside the number it judged,
and the tests assert the verdicts by calling these same functions.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from itertools import combinations

import numpy as np
from scipy.stats import spearmanr

from app.report.study import (
    EXPERIMENT_PAYLOADS,
    FIG6_FF_FUZZY,
    FIG7_FF_PID,
    FIG13_FF_FUZZY,
    FIG14_FUZZY,
    SIMULATION_PAYLOADS,
    Grid,
    Run,
    Study,
)
from pamcore.metrics import CURVATURE_CUTOFF_HZ, combined_score, smooth

YES, PARTLY, NO = "yes", "partly", "no"


@dataclass(frozen=True)
class Claim:
    key: str
    figure: str
    plant: str
    paper: str  # the paper's words or figure
    criterion: str  # yes if ...; partly if ...
    measured: str
    verdict: str
    why: str  # one sentence for a "partly" or "no": which part of the model, which unknown of the rig

    def as_dict(self) -> dict[str, str]:
        return asdict(self)


def grade(yes: bool, partly: bool = False) -> str:
    return YES if yes else PARTLY if partly else NO


def _claim(
    key: str, figure: str, plant: str, paper: str, criterion: str, measured: str, verdict: str, why: str
) -> Claim:
    return Claim(key, figure, plant, paper, criterion, measured, verdict, "" if verdict == YES else why)


def _phase(r: Run, name: str) -> float:
    return r.metrics.phases[name].rms_error_deg


def _pressure_following(r: Run) -> float:
    """RMS of measured minus desired pressure over the run, as a fraction of the peak desired pressure."""
    res = r.result
    return float(np.sqrt(np.mean((res.pressure_measured - res.pressure_desired) ** 2)) / np.max(res.pressure_desired))


def _hold_pressure_kpa(r: Run) -> float:
    """Mean measured pressure over the last 2 s of the hold [kPa]."""
    hold = r.result.trajectory.phase("hold")
    window = (r.result.t >= hold.end_s - 2.0) & (r.result.t < hold.end_s)
    return float(np.mean(r.result.pressure_measured[window]) / 1e3)


def _fmt_list(values: list[float], unit: str, digits: int = 2) -> str:
    return ", ".join(f"{v:.{digits}f}{unit}" for v in values)


# Fig 5 ------------------------------------------------------------------------------------------------


def fig5_j_optimum(s: Study) -> Claim:
    g = s.fig5
    assert g is not None
    g1, h = g.best("j")
    yes = abs(g1 - 0.45) <= 0.1 + 1e-9 and abs(h - 0.65) <= 0.15 + 1e-9
    partly = abs(g1 - 0.45) <= 0.2 + 1e-9 and abs(h - 0.65) <= 0.3 + 1e-9
    return _claim(
        "fig05.j_optimum",
        "Fig 5",
        s.sim_plant,
        "combined metric J optimal at g1 = 0.45, h = 0.65 (fuzzy, 23 kg, g2 = 0.6)",
        f"yes if the J optimum of the g1 {g.x[0]:g}-{g.x[-1]:g} × h {g.y[0]:g}-{g.y[-1]:g} grid is within ±0.1 in g1 "
        "and ±0.15 in h of (0.45, 0.65); partly within ±0.2 / ±0.3",
        f"J optimum g1 = {g1:.3g}, h = {h:.3g} (J = {g.j.min():.2f})",
        grade(yes, partly),
        "the fuzzy output universe, the valve table and the rig's friction are not given by the paper and shift it.",
    )


def fig5_separate_optima(s: Study) -> Claim:
    g = s.fig5
    assert g is not None
    nu, om, j = g.best("nu"), g.best("omega"), g.best("j")
    step_x, step_y = float(g.x[1] - g.x[0]), float(g.y[1] - g.y[0])

    def apart(a: tuple[float, float], b: tuple[float, float]) -> bool:
        return abs(a[0] - b[0]) >= 2 * step_x - 1e-9 or abs(a[1] - b[1]) >= 2 * step_y - 1e-9

    yes = apart(nu, om) and j != nu and j != om
    return _claim(
        "fig05.separate_optima",
        "Fig 5",
        s.sim_plant,
        "the optima of the error metric ν and the smoothness metric ω differ; J returns a new optimum",
        "yes if the ν and ω optima are two or more grid steps apart and the J optimum is neither; "
        "partly if only the first holds",
        f"ν optimum (g1, h) = ({nu[0]:.3g}, {nu[1]:.3g}); ω optimum ({om[0]:.3g}, {om[1]:.3g}); "
        f"J optimum ({j[0]:.3g}, {j[1]:.3g})",
        grade(yes, apart(nu, om)),
        "J lands on the optimum of one of the two metrics here.",
    )


def fig5_flat_basin(s: Study) -> Claim:
    g = s.fig5
    assert g is not None
    i, k = np.unravel_index(int(np.argmin(g.j)), g.j.shape)
    around = g.j[max(i - 1, 0) : i + 2, max(k - 1, 0) : k + 2]
    worst = float(np.max(around) / g.j.min() - 1.0)
    return _claim(
        "fig05.flat_basin",
        "Fig 5",
        s.sim_plant,
        "the area directly surrounding this minimum is smooth and relatively flat",
        "yes if every grid neighbour of the J optimum has J within 15 % of the minimum; partly within 30 %",
        f"worst neighbour {worst:.0%} above the minimum",
        grade(worst <= 0.15, worst <= 0.30),
        "J changes by half within one grid step (0.075 in g1, 0.15 in h): the loop's sensitivity near the optimum "
        "is set by the valve's small-opening table, an assumption (docs/model.md §5), and by the measured "
        "angle's noise "
        "left in ω after smoothing.",
    )


# Figs 6-7 ---------------------------------------------------------------------------------------------


def _fig6(s: Study) -> list[Run]:
    return [s.get(s.sim_plant, "ff+fuzzy", p, FIG6_FF_FUZZY) for p in SIMULATION_PAYLOADS]


def _fig7(s: Study) -> list[Run]:
    return [s.get(s.sim_plant, "ff+pid", p, FIG7_FF_PID) for p in SIMULATION_PAYLOADS]


def fig6_tracks(s: Study) -> Claim:
    rms = [r.metrics.overall.rms_error_deg for r in _fig6(s)]
    return _claim(
        "fig06.tracks",
        "Fig 6",
        s.sim_plant,
        "the reference trajectory is closely followed in all three cases (ff + fuzzy, k_M = 1.0)",
        "yes if the RMS error over 25 s is below 3° at 11, 23 and 45 kg; partly below 5°",
        "RMS " + _fmt_list(rms, "°"),
        grade(max(rms) < 3.0, max(rms) < 5.0),
        "the lift at 45 kg is flow-limited: the valve cannot fill the muscles as fast as the ramp needs.",
    )


def fig6_pressure_followed(s: Study) -> Claim:
    frac = [_pressure_following(r) for r in _fig6(s)]
    return _claim(
        "fig06.pressure_followed",
        "Fig 6",
        s.sim_plant,
        "the pressure is closely followed in all three cases",
        "yes if the RMS of measured minus desired pressure is at most 10 % of the peak desired pressure at "
        "every payload; partly at most 20 %",
        "RMS(P − P_d) / max P_d = " + ", ".join(f"{v:.1%}" for v in frac),
        grade(max(frac) <= 0.10, max(frac) <= 0.20),
        "at the low rest pressures the plant's force deficit makes the feedback hold a pressure the model does not.",
    )


def fig6_pressure_grows(s: Study) -> Claim:
    kpa = [_hold_pressure_kpa(r) for r in _fig6(s)]
    return _claim(
        "fig06.pressure_grows",
        "Fig 6",
        s.sim_plant,
        "larger payloads require higher pressure to achieve the maximum angle",
        "yes if the mean pressure over the last 2 s of the hold rises strictly with payload (11 < 23 < 45 kg)",
        "hold pressure " + _fmt_list(kpa, " kPa", 0),
        grade(bool(np.all(np.diff(kpa) > 0))),
        "the closed loop does not reach the hold angle at the heavier payload.",
    )


def fig6_lift_error_grows(s: Study) -> Claim:
    lift = [_phase(r, "lift") for r in _fig6(s)]
    grows = bool(np.all(np.diff(lift) > 0))
    return _claim(
        "fig06.lift_error_grows",
        "Fig 6",
        s.sim_plant,
        "error during the lift ramp increases with increasing payload",
        "yes if the lift-phase RMS error rises strictly 11 < 23 < 45 kg and by more than 0.5° from 11 to 45 kg; "
        "partly if it only rises",
        "lift RMS " + _fmt_list(lift, "°"),
        grade(grows and lift[-1] - lift[0] > 0.5, grows),
        "at 11 kg the lift starts from a pressure deep in paper-sim's low-pressure deficit (docs/model.md §2.1), which "
        "delays it; the paper's simulation mismatched only force, friction and inertia (its §4.2).",
    )


def fig7_return_error(s: Study) -> Claim:
    fuzzy = [_phase(r, "return") for r in _fig6(s)]
    pid = [_phase(r, "return") for r in _fig7(s)]
    more = [p > f for p, f in zip(pid, fuzzy, strict=True)]
    slight = all(p < 2.0 * f for p, f in zip(pid, fuzzy, strict=True))
    return _claim(
        "fig07.return_error",
        "Fig 7",
        s.sim_plant,
        "ff + PID: slightly increased error in the return stage compared with ff + fuzzy",
        "yes if the return-phase RMS of ff + PID exceeds that of ff + fuzzy at all three payloads, by less than 2×; "
        "partly if it exceeds it at two",
        f"return RMS ff+pid {_fmt_list(pid, '°')} vs ff+fuzzy {_fmt_list(fuzzy, '°')}",
        grade(all(more) and slight, sum(more) >= 2),
        "at 23 and 45 kg the PID's k_P = 5 vents faster on the return than the fuzzy output does, and its integral "
        "holds little at the end of the hold, so the windup the paper blames does not build up in this model.",
    )


def fig67_no_overshoot(s: Study) -> Claim:
    runs = _fig6(s) + _fig7(s)
    worst = max(max(r.metrics.overall.overshoot_deg, r.metrics.overall.undershoot_deg) for r in runs)
    return _claim(
        "fig06_07.no_overshoot",
        "Figs 6-7",
        s.sim_plant,
        "in both trials ... no overshoot is present",
        "yes if no run of Figs 6-7 goes more than 1° above the hold angle or below the rest angle; partly 2°",
        f"largest over- or undershoot {worst:.2f}°",
        grade(worst < 1.0, worst < 2.0),
        "at k_M = 1.0 the feedforward drives the pressure to the model's rest pressure, which inside paper-sim's "
        "low-pressure deficit (docs/model.md §2.1, not in the paper's simulation) no longer holds the arm: it sinks "
        "below the rest angle.",
    )


# Figs 8-9 ---------------------------------------------------------------------------------------------


def _fig8_subset(g: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The two k_P rows of Fig 8 (1.4 and 2.6), with J normalised over them alone."""
    rows = [int(np.argmin(np.abs(g.x - v))) for v in (1.4, 2.6)]
    nu, om = g.nu[rows], g.omega[rows]
    return g.x[rows], nu, om, combined_score(nu, om)


def _arg(values: np.ndarray, kp: np.ndarray, ki: np.ndarray) -> tuple[float, float]:
    i, k = np.unravel_index(int(np.argmin(values)), values.shape)
    return float(kp[i]), float(ki[k])


def fig8_metrics_disagree(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    kp, nu, om, _ = _fig8_subset(g)
    best_nu, best_om = _arg(nu, kp, g.y), _arg(om, kp, g.y)
    return _claim(
        "fig08.metrics_disagree",
        "Fig 8",
        s.rig_plant,
        "each metric gives its best response with a different k_P, at a different k_I",
        "on k_P ∈ {1.4, 2.6} × the k_I sweep (23 kg): yes if the ν and ω optima differ in k_P and in k_I; "
        "partly if they differ in one",
        f"ν best (k_P, k_I) = {best_nu}; ω best {best_om}",
        grade(
            best_nu[0] != best_om[0] and best_nu[1] != best_om[1],
            best_nu != best_om,
        ),
        "the smoothness metric here prefers the same proportional gain as the error metric.",
    )


def fig8_combined_best(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    kp, _, _, j = _fig8_subset(g)
    best = _arg(j, kp, g.y)
    near_ki = abs(best[1] - 2.5) <= 0.5 + 1e-9
    return _claim(
        "fig08.combined_best",
        "Fig 8",
        s.rig_plant,
        "the combined metric is best at k_P = 1.4, k_I = 2.5",
        "yes if the J optimum over k_P ∈ {1.4, 2.6} is k_P = 1.4 with k_I within ±0.5 of 2.5; "
        "partly if one of the two holds",
        f"J best (k_P, k_I) = {best}",
        grade(best[0] == 1.4 and near_ki, best[0] == 1.4 or near_ki),
        "J prefers a smaller k_I than the paper's 2.5: the rig's friction and payload swing, which shape its k_I "
        "optimum, are not in the model.",
    )


def fig8_best_error_oscillates(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    _, nu, om, j = _fig8_subset(g)
    picks = {name: np.unravel_index(int(np.argmin(m)), m.shape) for name, m in (("ν", nu), ("ω", om), ("J", j))}
    omega_at = {name: float(om[idx]) for name, idx in picks.items()}
    return _claim(
        "fig08.best_error_oscillates",
        "Fig 8",
        s.rig_plant,
        "'Best Error' follows the desired angle closest but has the largest oscillations",
        "yes if, of the ν-, ω- and J-best runs, the ν-best has the largest ω",
        "ω of the best runs: " + ", ".join(f"{k} {v:.3f}" for k, v in omega_at.items()),
        grade(omega_at["ν"] >= max(omega_at.values())),
        "the least-error PID run here is also smooth: the model has less stick-slip than the rig.",
    )


def fig9_sim_predicts_gains(s: Study) -> Claim:
    sim, rig = s.pid[s.sim_plant].best("j"), s.pid[s.rig_plant].best("j")
    d_kp, d_ki = abs(sim[0] - rig[0]), abs(sim[1] - rig[1])
    return _claim(
        "fig09.sim_predicts_gains",
        "Fig 9",
        f"{s.sim_plant} vs {s.rig_plant}",
        "the experimental PID gains are within a reasonable range of those simulated",
        "J-optimal (k_P, k_I) at 23 kg on the two plants: yes if within 0.4 in k_P and 1.0 in k_I; partly if one holds",
        f"{s.sim_plant} {sim}, {s.rig_plant} {rig}",
        grade(d_kp <= 0.4 + 1e-9 and d_ki <= 1.0 + 1e-9, d_kp <= 0.4 + 1e-9 or d_ki <= 1.0 + 1e-9),
        "the two plants differ only in the low-pressure deficit, so the optimum moves with it.",
    )


# Fig 10 -----------------------------------------------------------------------------------------------


def _pid(s: Study) -> list[Run]:
    return [s.get(s.rig_plant, "pid", p) for p in EXPERIMENT_PAYLOADS]


def fig10_start_delay(s: Study) -> Claim:
    delays = [r.metrics.start_delay_s for r in _pid(s)]
    return _claim(
        "fig10.start_delay",
        "Fig 10",
        s.rig_plant,
        "the joint initiated positive rotation with about 1 s of delay",
        "start delay (lift start until θ is 1° up), PID at 11/23/34 kg: yes if all in 0.6-1.4 s; partly in 0.4-1.8 s",
        "start delay " + _fmt_list(delays, " s"),
        grade(all(0.6 <= d <= 1.4 for d in delays), all(0.4 <= d <= 1.8 for d in delays)),
        "the valve's dead band and the pressure needed to lift off the rest are assumptions (docs/model.md §5).",
    )


def fig10_delay_grows(s: Study) -> Claim:
    delays = [r.metrics.start_delay_s for r in _pid(s)]
    return _claim(
        "fig10.delay_grows",
        "Fig 10",
        s.rig_plant,
        "additional payload prevented contraction until the pressure increased, which slightly added to the delay",
        "yes if the start delay rises strictly 11 < 23 < 34 kg; partly if 34 kg's exceeds 11 kg's",
        "start delay " + _fmt_list(delays, " s"),
        grade(bool(np.all(np.diff(delays) > 0)), delays[-1] > delays[0]),
        "the rest pressure already holds each payload, so the extra pressure to start is small.",
    )


def fig10_error_grows(s: Study) -> Claim:
    nu = [r.metrics.overall.nu for r in _pid(s)]
    return _claim(
        "fig10.error_grows",
        "Fig 10",
        s.rig_plant,
        "the cumulative angle error over the trajectory also increases with payload",
        "yes if ν (eq 15) rises strictly 11 < 23 < 34 kg; partly if 34 kg's exceeds 11 kg's",
        "ν " + _fmt_list(nu, " rad² s", 4),
        grade(bool(np.all(np.diff(nu) > 0)), nu[-1] > nu[0]),
        "the PID gains hold the error nearly independent of payload in this model.",
    )


def fig10_return_windup(s: Study) -> Claim:
    r = s.get(s.rig_plant, "pid", 34.0)
    bounded = s.windup_bounded
    assert bounded is not None
    ratio = _phase(r, "return") / _phase(r, "lift")
    helped = _phase(bounded, "return") < _phase(r, "return")
    return _claim(
        "fig10.return_windup",
        "Fig 10",
        s.rig_plant,
        "large error in the return stage; with 34 kg attributable to integrator windup",
        "yes if at 34 kg the return-phase RMS is at least 1.5× the lift-phase RMS and bounding the integral "
        "(0.3 V) lowers it; partly if one holds",
        f"return/lift RMS {ratio:.2f}; return RMS {_phase(r, 'return'):.2f}° unbounded, "
        f"{_phase(bounded, 'return'):.2f}° bounded",
        grade(ratio >= 1.5 and helped, ratio >= 1.5 or helped),
        "in this model the integral is what opens the vent on the return: bounding it makes the return slower, so "
        "the return error is the valve's small opening for small commands, not an integrator that must unwind.",
    )


def fig10_overshoot_past_rest(s: Study) -> Claim:
    under = s.get(s.rig_plant, "pid", 34.0).metrics.overall.undershoot_deg
    return _claim(
        "fig10.overshoot_past_rest",
        "Fig 10",
        s.rig_plant,
        "a considerable overshoot past the rest position when the arm is lowered (34 kg)",
        "yes if PID at 34 kg goes more than 2° below the rest angle; partly more than 0.5°",
        f"{under:.2f}° below rest",
        grade(under > 2.0, under > 0.5),
        "the integrator unwinds faster in the model than on the rig.",
    )


def fig10_bound_cuts(s: Study) -> Claim:
    off = s.get(s.rig_plant, "pid", 34.0).metrics.overall.undershoot_deg
    assert s.windup_bounded is not None
    on = s.windup_bounded.metrics.overall.undershoot_deg
    cut = 1.0 - on / off if off > 0 else 0.0
    return _claim(
        "fig10.bound_cuts",
        "Fig 10",
        s.rig_plant,
        "this problem could be mitigated by preventing the integral term from increasing over certain bounds",
        "yes if bounding |k_I ∫e| at 0.3 V cuts the undershoot at 34 kg by at least 60 %; partly by 30 %",
        f"{off:.2f}° → {on:.2f}° ({cut:.0%} less)",
        grade(cut >= 0.6, cut >= 0.3),
        "part of the undershoot comes from the proportional term on the fast return, which no bound removes.",
    )


def fig10_bound_not_complete(s: Study) -> Claim:
    assert s.windup_bounded is not None
    on = s.windup_bounded.metrics.overall.undershoot_deg
    return _claim(
        "fig10.bound_not_complete",
        "Fig 10",
        s.rig_plant,
        "an anti-windup will not remove this overshoot completely, unless the integral gain is set to zero",
        "yes if the bounded PID still goes more than 0.2° below rest at 34 kg",
        f"{on:.2f}° below rest with the bound",
        grade(on > 0.2),
        "with the bound the model's arm stops at the rest angle: the rig's hysteresis and friction are not in it.",
    )


# Figs 11-12 -------------------------------------------------------------------------------------------


def _fuzzy(s: Study) -> list[Run]:
    return [s.get(s.rig_plant, "fuzzy", p) for p in EXPERIMENT_PAYLOADS]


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
        "all three joint angle trajectories are similar in shape (fuzzy, 11/23/34 kg)",
        "yes if the RMS difference between any two of the three angle traces is below 3°; partly below 5°",
        "pairwise RMS difference " + _fmt_list(diffs, "°"),
        grade(max(diffs) < 3.0, max(diffs) < 5.0),
        "the lighter payloads rise earlier: the fuzzy gains act alike but the plant's start does not.",
    )


def fig11_no_overshoot(s: Study) -> Claim:
    worst = max(max(r.metrics.overall.overshoot_deg, r.metrics.overall.undershoot_deg) for r in _fuzzy(s))
    return _claim(
        "fig11.no_overshoot",
        "Fig 11",
        s.rig_plant,
        "there is no overshoot (fuzzy)",
        "yes if no fuzzy run goes more than 0.5° above the hold or below the rest angle; partly 1.5°",
        f"largest over- or undershoot {worst:.2f}°",
        grade(worst < 0.5, worst < 1.5),
        "with the ±2.5 output universe (docs/model.md §7; the paper does not print it) the fuzzy output "
        "carries the arm "
        "about a degree past the hold angle.",
    )


def fig11_short_of_hold(s: Study) -> Claim:
    ss = [r.metrics.phases["hold"].steady_state_error_deg for r in _fuzzy(s)]
    inside = [0.3 <= v <= 5.0 for v in ss]
    return _claim(
        "fig11.short_of_hold",
        "Fig 11",
        s.rig_plant,
        "the arm, while close, does not quite reach the desired hold angle",
        "yes if the error over the last second of the hold is 0.3-5° short of the hold angle at all three "
        "payloads; partly at one or two",
        "hold error " + _fmt_list(ss, "°"),
        grade(all(inside), any(inside)),
        "the fuzzy arm ends the hold above the hold angle, not short of it: with the ±2.5 output universe "
        "(docs/model.md §7) its output is strong enough to overshoot where the paper's stopped short.",
    )


def fig11_better_than_pid(s: Study) -> Claim:
    fz = [r.metrics.overall.rms_error_deg for r in _fuzzy(s)]
    pid = [r.metrics.overall.rms_error_deg for r in _pid(s)]
    better = [f < p for f, p in zip(fz, pid, strict=True)]
    return _claim(
        "fig11.better_than_pid",
        "Fig 11",
        s.rig_plant,
        "making the closed-loop tracking appear better overall with the fuzzy controller than the PID controller",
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


def fig11_gradual_return(s: Study) -> Claim:
    fz = [_peak_speed(r, "return") for r in _fuzzy(s)]
    pid = [_peak_speed(r, "return") for r in _pid(s)]
    slower = [f < p for f, p in zip(fz, pid, strict=True)]
    return _claim(
        "fig11.gradual_return",
        "Fig 11",
        s.rig_plant,
        "more gradual movement during the return stage (fuzzy vs PID)",
        "yes if fuzzy's peak angular speed in the return phase is below PID's at 11, 23 and 34 kg; partly at one "
        "or two",
        f"peak return speed fuzzy {_fmt_list(fz, ' °/s', 1)} vs PID {_fmt_list(pid, ' °/s', 1)}",
        grade(all(slower), any(slower)),
        "PID's return is no faster than fuzzy's here: its integral does not hold the arm up and then release it.",
    )


def fig12_fuzzy_lag(s: Study) -> Claim:
    lags = [r.metrics.overall.lag_s for r in _fuzzy(s)]
    return _claim(
        "fig12.fuzzy_lag",
        "Fig 12",
        s.rig_plant,
        "the consistent lag of about 0.75 s in each fuzzy control case",
        "lift-phase lag (−1…+3 s search): yes if 0.5-1.0 s at 11, 23 and 34 kg; partly 0.3-1.3 s",
        "lift lag " + _fmt_list(lags, " s"),
        grade(all(0.5 <= v <= 1.0 for v in lags), all(0.3 <= v <= 1.3 for v in lags)),
        "with the ±2.5 output universe (docs/model.md §7) the fuzzy controller opens the valve further than "
        "the paper's "
        "did; the universe and the valve's small-opening table are not given by the paper.",
    )


def fig12_fuzzy_lags_more(s: Study) -> Claim:
    fz, pid = (
        s.get(s.rig_plant, "fuzzy", 23.0).metrics.overall.lag_s,
        s.get(s.rig_plant, "pid", 23.0).metrics.overall.lag_s,
    )
    return _claim(
        "fig12.fuzzy_lags_more",
        "Fig 12",
        s.rig_plant,
        "the fuzzy controller lags during the lift stage more than with PID (23 kg)",
        "yes if fuzzy's lift lag exceeds PID's by at least 0.1 s; partly if it exceeds it",
        f"lift lag fuzzy {fz:.2f} s, PID {pid:.2f} s",
        grade(fz - pid >= 0.1, fz > pid),
        "with h = 0.65 and the ±2.5 universe the fuzzy output opens the valve about as fast as PID.",
    )


def fig12_pid_slow_return(s: Study) -> Claim:
    fz = s.get(s.rig_plant, "fuzzy", 23.0).metrics.phases["return"].lag_s
    pid = s.get(s.rig_plant, "pid", 23.0).metrics.phases["return"].lag_s
    return _claim(
        "fig12.pid_slow_return",
        "Fig 12",
        s.rig_plant,
        "PID generally reacts more slowly to the return stage (mainly due to integrator windup)",
        "yes if PID's return-phase lag exceeds fuzzy's at 23 kg by at least 0.1 s; partly if it exceeds it",
        f"return lag PID {pid:.2f} s, fuzzy {fz:.2f} s",
        grade(pid - fz >= 0.1, pid > fz),
        "in this model the PID's integral is what opens the vent on the return (bounding it slows the return, see "
        "fig10.return_windup), while the fuzzy output, with no integral, vents slowly near the reference.",
    )


def fig12_fuzzy_oscillates_more(s: Study) -> Claim:
    fz = s.get(s.rig_plant, "fuzzy", 23.0).metrics.phases["lift"].omega
    pid = s.get(s.rig_plant, "pid", 23.0).metrics.phases["lift"].omega
    return _claim(
        "fig12.fuzzy_oscillates_more",
        "Fig 12",
        s.rig_plant,
        "in lifting the payload, fuzzy control produces more oscillation",
        "yes if fuzzy's lift-phase ω (on the smoothed measured angle) exceeds PID's at 23 kg",
        f"lift ω fuzzy {fz:.3f}, PID {pid:.3f}",
        grade(fz > pid),
        "the model's fuzzy lift is smoother than PID's: the payload swing the paper names is not modelled (a point "
        "mass at the tip).",
    )


def fig12_pid_overshoot_persists(s: Study) -> Claim:
    r = s.get(s.rig_plant, "pid", 23.0)
    over = r.metrics.overall.overshoot_deg
    end_of_hold = r.metrics.phases["hold"].steady_state_error_deg
    return _claim(
        "fig12.pid_overshoot_persists",
        "Fig 12",
        s.rig_plant,
        "the overshoot seen with the PID controller does not self-correct until after the return stage has begun",
        "yes if PID at 23 kg goes more than 0.5° above the hold angle and is still more than 0.3° above it over "
        "the last second of the hold; partly if only the first",
        f"overshoot {over:.2f}°, error at the end of the hold {end_of_hold:.2f}° (negative: above)",
        grade(over > 0.5 and end_of_hold < -0.3, over > 0.5),
        "the model's PID overshoots but then hunts below the hold angle within the hold: the rig's stick-slip and "
        "hysteresis, which hold an overshoot in place, are milder in the model.",
    )


# Fig 13 -----------------------------------------------------------------------------------------------


def _fig13(s: Study) -> tuple[Run, Run]:
    return s.get(s.sim_plant, "ff+fuzzy", 45.0, FIG13_FF_FUZZY), s.get(s.rig_plant, "ff+fuzzy", 45.0, FIG13_FF_FUZZY)


def fig13_agree_but_rest(s: Study) -> Claim:
    sim, rig = _fig13(s)
    before = sim.result.t < sim.result.trajectory.phase("final_rest").start_s
    diff = float(np.degrees(np.sqrt(np.mean((sim.result.theta_measured - rig.result.theta_measured)[before] ** 2))))
    return _claim(
        "fig13.agree_but_rest",
        "Fig 13",
        f"{s.sim_plant} vs {s.rig_plant}",
        "the only major difference between simulation and experiment is the final resting angle (45 kg)",
        "yes if the two plants' angle traces differ by less than 1.5° RMS before the final rest; partly 3°",
        f"RMS difference before the final rest {diff:.2f}°",
        grade(diff < 1.5, diff < 3.0),
        "the larger deficit also slows the start of the lift, which the paper's traces do not show.",
    )


def fig13_final_rest_error(s: Study) -> Claim:
    sim, rig = _fig13(s)
    e_sim = abs(sim.metrics.phases["final_rest"].steady_state_error_deg)
    e_rig = abs(rig.metrics.phases["final_rest"].steady_state_error_deg)
    return _claim(
        "fig13.final_rest_error",
        "Fig 13",
        f"{s.sim_plant} vs {s.rig_plant}",
        "a steady-state error at the final rest even after 5 s in the experiment, from the low-pressure model error",
        "yes if the rig-like |error| over the last second of the final rest is at least 1° and twice "
        "paper-sim's; partly at least 0.5°",
        f"|final-rest error| {s.rig_plant} {e_rig:.2f}°, {s.sim_plant} {e_sim:.2f}°",
        grade(e_rig >= 1.0 and e_rig >= 2.0 * e_sim, e_rig >= 0.5),
        "at 45 kg the rest pressure is close to the 0.275 MPa threshold, where rig-like's deficit is small; the "
        "joint friction and muscle hysteresis the paper also blames are not in the model.",
    )


# Fig 14 -----------------------------------------------------------------------------------------------


def _km(s: Study) -> tuple[np.ndarray, list[float], int]:
    rms = [r.metrics.overall.rms_error_deg for r in s.km_runs]
    return s.km_values, rms, int(np.argmin(rms))


def fig14_optimum(s: Study) -> Claim:
    km, rms, best = _km(s)
    return _claim(
        "fig14.optimum",
        "Fig 14",
        s.rig_plant,
        "the optimal gain based on an RMS error over the 25 s interval is k_M = 0.5 (ff + fuzzy, 23 kg)",
        f"k_M {km[0]:g}-{km[-1]:g}: yes if the RMS optimum is within ±0.2 of 0.5; partly within 0.2-1.0",
        f"optimum k_M = {km[best]:g} ({rms[best]:.2f}° RMS; {rms[0]:.2f}° at 0, {rms[-1]:.2f}° at {km[-1]:g})",
        grade(abs(km[best] - 0.5) <= 0.2 + 1e-9, 0.2 <= km[best] <= 1.0),
        "the optimum follows the low-pressure deficit, a parameter guessed for the rig (docs/model.md §2.3).",
    )


def fig14_km0_lags(s: Study) -> Claim:
    km, rms, best = _km(s)
    lag0, lag_best = s.km_runs[0].metrics.overall.lag_s, s.km_runs[best].metrics.overall.lag_s
    alone = s.get(s.rig_plant, "fuzzy", 23.0, FIG14_FUZZY).metrics.overall
    yes = lag0 > lag_best and rms[0] - rms[best] >= 0.2
    partly = alone.lag_s > lag_best and alone.rms_error_deg - rms[best] >= 0.2
    return _claim(
        "fig14.km0_lags",
        "Fig 14",
        s.rig_plant,
        "with k_M = 0 (pure fuzzy feedback) the responsiveness is low, and the lag increases error",
        "yes if k_M = 0 lags the lift more than the optimum and its RMS error is at least 0.2° higher; partly if "
        "that holds for fuzzy alone with the same gains (the paper's reading of k_M = 0)",
        f"lift lag {lag0:.2f} s at k_M = 0, {lag_best:.2f} s at {km[best]:g}, {alone.lag_s:.2f} s fuzzy alone; "
        f"RMS {rms[0]:.2f}°, {rms[best]:.2f}°, {alone.rms_error_deg:.2f}°",
        grade(yes, partly),
        "k_M = 0 is not pure feedback in eq 13: the flow that keeps the pressure while the volume changes "
        "(α P V̇ / R T α) stays, and it alone carries the lift.",
    )


def _final_rest_errors(s: Study) -> list[float]:
    return [abs(r.metrics.phases["final_rest"].steady_state_error_deg) for r in s.km_runs]


def fig14_km0_lowest_rest_error(s: Study) -> Claim:
    km = s.km_values
    errors = _final_rest_errors(s)
    lowest = int(np.argmin(errors))
    return _claim(
        "fig14.km0_lowest_rest_error",
        "Fig 14",
        s.rig_plant,
        "k_M = 0 has the lowest steady-state error at the initial/final angle, where the model is inaccurate",
        "yes if the |error| over the last second of the final rest is lowest at k_M = 0; partly if k_M = 0 is "
        "within 0.2° of the lowest",
        f"lowest at k_M = {km[lowest]:g} ({errors[lowest]:.2f}°); {errors[0]:.2f}° at k_M = 0",
        grade(lowest == 0, errors[0] - errors[lowest] <= 0.2),
        "fuzzy feedback alone has not finished the return 5 s later: the model's fuzzy return is slower than the "
        "rig's, so a little feedforward helps it settle before the rest angle's error takes over.",
    )


def fig14_rest_error_grows(s: Study) -> Claim:
    km = s.km_values
    errors = np.array(_final_rest_errors(s))
    upper = km >= 0.5 - 1e-9
    rho = float(spearmanr(km[upper], errors[upper]).statistic)
    return _claim(
        "fig14.rest_error_grows",
        "Fig 14",
        s.rig_plant,
        "as k_M increases ... the steady-state error at low angles (low pressures) increases",
        "Spearman ρ of the final-rest |error| against k_M over k_M ≥ 0.5: yes if ρ ≥ 0.8; partly ρ ≥ 0.5",
        f"ρ = {rho:.2f}; final-rest |error| {errors[upper][0]:.2f}° at {km[upper][0]:g} to "
        f"{errors[upper][-1]:.2f}° at {km[upper][-1]:g}",
        grade(rho >= 0.8, rho >= 0.5),
        "the rest-angle error saturates once the feedforward holds the model's pressure exactly.",
    )


def fig14_pressure_follows(s: Study) -> Claim:
    km = s.km_values
    frac = [_pressure_following(r) for r in s.km_runs]
    rho = float(spearmanr(km, frac).statistic)
    return _claim(
        "fig14.pressure_follows",
        "Fig 14",
        s.rig_plant,
        "trials with higher k_M follow the predicted pressure (dotted line) more closely",
        "Spearman ρ of RMS(P − P_d) against k_M over the sweep: yes if ρ ≤ −0.8; partly ρ ≤ −0.5",
        f"ρ = {rho:.2f}; RMS(P − P_d) / max P_d {frac[0]:.1%} at 0 to {frac[-1]:.1%} at {km[-1]:g}",
        grade(rho <= -0.8, rho <= -0.5),
        "at low angles the feedback fights the model's pressure, so a higher k_M does not close the gap there.",
    )


# Fig 15 -----------------------------------------------------------------------------------------------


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
        "the feedforward term increases accuracy in all stages of the response (11 kg)",
        "phase RMS of ff+pid vs pid and ff+fuzzy vs fuzzy over lift, hold, return and final rest: yes if "
        "feedforward is better in all 8; partly in 6",
        f"better in {n_won} of 8" + (f" (not: {', '.join(lost)})" if lost else ""),
        grade(n_won == 8, n_won >= 6),
        "at 11 kg the rest and early-lift pressures lie inside rig-like's low-pressure deficit, where the "
        "feedforward's nominal model asks for too little pressure, so in some stages the feedback alone does better.",
    )


def fig15_less_oscillation(s: Study) -> Claim:
    ffpid, pid = (
        s.get(s.rig_plant, "ff+pid", 11.0).metrics.overall.omega,
        s.get(s.rig_plant, "pid", 11.0).metrics.overall.omega,
    )
    return _claim(
        "fig15.less_oscillation",
        "Fig 15",
        s.rig_plant,
        "feedforward with PID control also decreases oscillation in comparison to PID control alone",
        "yes if ω of ff+pid is below ω of PID at 11 kg",
        f"ω ff+pid {ffpid:.3f}, PID {pid:.3f}",
        grade(ffpid < pid),
        "with k_P = 5 ff+PID hunts at hold on rig-like (docs/model.md §2.3), more than PID alone with k_P = 1.4; the "
        "damping b that sets this is an assumption.",
    )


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
        "model-based feedforward with feedback is more accurate than feedback alone, for varying payloads",
        "yes if both feedforward controllers have a lower RMS error than both feedback ones at 11, 23 and "
        "45 kg; partly at two of them",
        "; ".join(rows),
        grade(all(ok), sum(ok) >= 2),
        "at that payload one feedforward controller loses at the rest angles, where the model is poor.",
    )


# Fig 16 and §6 ----------------------------------------------------------------------------------------


def fig16_deflection(s: Study) -> Claim:
    d = s.disturbance
    assert d is not None
    return _claim(
        "fig16.deflection",
        "Fig 16",
        s.rig_plant,
        "the system deflects by about 10 deg when 27 kg is added (ff + PID)",
        "27 kg added over 2 s at hold: yes if the largest deflection is 5-15°; partly 3-20°",
        f"{d.deflection_deg:.1f}°",
        grade(5.0 <= d.deflection_deg <= 15.0, 3.0 <= d.deflection_deg <= 20.0),
        "how fast the person gets in (2 s here) is not given and sets the deflection.",
    )


def fig16_recovery(s: Study) -> Claim:
    d = s.disturbance
    assert d is not None
    return _claim(
        "fig16.recovery",
        "Fig 16",
        s.rig_plant,
        "but soon recovers to the desired angle",
        "yes if the arm is back within 2° within 5 s of the start of loading; partly within 8 s",
        f"{d.recovered_after_s:.2f} s",
        grade(d.recovered_after_s <= 5.0, d.recovered_after_s <= 8.0),
        "the feedforward assumes the empty arm, so only the integral brings it back.",
    )


def sec6_stable(s: Study) -> Claim:
    growing = [f"{x.controller} {x.payload_kg:g} kg" for x in s.stability if not x.bounded]
    worst = max(s.stability, key=lambda x: x.late_ptp_deg)
    return _claim(
        "sec6.stable",
        "§5-6",
        s.rig_plant,
        "stable because of the large passive damping component inherent to pneumatic muscles",
        "30-s hold, every controller at its listed gains, 0-45 kg: yes if no peak-to-peak over 20-30 s "
        "exceeds 1.25× that over 5-15 s (or 1°)",
        ("all bounded" if not growing else "growing: " + ", ".join(growing))
        + f"; largest late peak-to-peak {worst.late_ptp_deg:.2f}° ({worst.controller} {worst.payload_kg:g} kg)",
        grade(not growing),
        "a gain set grows an oscillation on the rig-like plant: the damping b is an assumption.",
    )


CLAIMS: tuple[Callable[[Study], Claim], ...] = (
    fig5_j_optimum,
    fig5_separate_optima,
    fig5_flat_basin,
    fig6_tracks,
    fig6_pressure_followed,
    fig6_pressure_grows,
    fig6_lift_error_grows,
    fig7_return_error,
    fig67_no_overshoot,
    fig8_metrics_disagree,
    fig8_combined_best,
    fig8_best_error_oscillates,
    fig9_sim_predicts_gains,
    fig10_start_delay,
    fig10_delay_grows,
    fig10_error_grows,
    fig10_return_windup,
    fig10_overshoot_past_rest,
    fig10_bound_cuts,
    fig10_bound_not_complete,
    fig11_similar_shape,
    fig11_no_overshoot,
    fig11_short_of_hold,
    fig11_better_than_pid,
    fig11_gradual_return,
    fig12_fuzzy_lag,
    fig12_fuzzy_lags_more,
    fig12_pid_slow_return,
    fig12_fuzzy_oscillates_more,
    fig12_pid_overshoot_persists,
    fig13_agree_but_rest,
    fig13_final_rest_error,
    fig14_optimum,
    fig14_km0_lags,
    fig14_km0_lowest_rest_error,
    fig14_rest_error_grows,
    fig14_pressure_follows,
    fig15_all_stages,
    fig15_less_oscillation,
    fig15_ff_beats_feedback,
    fig16_deflection,
    fig16_recovery,
    sec6_stable,
)


def claims(study: Study) -> list[Claim]:
    return [c(study) for c in CLAIMS]
