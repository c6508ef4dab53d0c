"""Fig 14: the k_M sweep of ff + fuzzy."""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from app.report.claims._base import (
    Claim,
    _claim,
    _pressure_following,
    grade,
    register,
)
from app.report.study import (
    FIG14_FUZZY,
    Run,
    Study,
)


def _km(s: Study) -> tuple[np.ndarray, list[float], int]:
    rms = [r.metrics.overall.rms_error_deg for r in s.km_runs]
    return s.km_values, rms, int(np.argmin(rms))


@register(calibrated=True)  # rig-like's p_lo (150 kPa) was chosen so that k_M has an interior optimum
def fig14_optimum(s: Study) -> Claim:
    km, rms, best = _km(s)
    return _claim(
        "fig14.optimum",
        "Fig 14",
        s.rig_plant,
        '§5.2.2: "The optimal gain based on an RMS error over the 25 s interval is $k_M = 0.5$"',
        f"k_M {km[0]:g}-{km[-1]:g}: yes if the RMS optimum is within ±0.2 of 0.5; partly within 0.2-1.0",
        f"optimum k_M = {km[best]:g} ({rms[best]:.2f}° RMS; {rms[0]:.2f}° at 0, {rms[-1]:.2f}° at {km[-1]:g})",
        grade(abs(km[best] - 0.5) <= 0.2 + 1e-9, 0.2 <= km[best] <= 1.0),
        "the optimum follows the low-pressure deficit, a parameter guessed for the rig (docs/model.md §2.3).",
    )


@register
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
        '§5.2.2: "With $k_M = 0$ (pure fuzzy feedback), the responsiveness is low, and the lag increases error"',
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


@register
def fig14_km0_lowest_rest_error(s: Study) -> Claim:
    km = s.km_values
    errors = _final_rest_errors(s)
    lowest = int(np.argmin(errors))
    return _claim(
        "fig14.km0_lowest_rest_error",
        "Fig 14",
        s.rig_plant,
        '§5.2.2: "this case has the lowest steady-state error at the initial/final angle, where the model is '
        'inaccurate"',
        "yes if the |error| over the last second of the final rest is lowest at k_M = 0; partly if k_M = 0 is "
        "within 0.2° of the lowest",
        f"lowest at k_M = {km[lowest]:g} ({errors[lowest]:.2f}°); {errors[0]:.2f}° at k_M = 0",
        grade(lowest == 0, errors[0] - errors[lowest] <= 0.2),
        "fuzzy feedback alone has not finished the return 5 s later: the model's fuzzy return is slower than the "
        "rig's, so a little feedforward helps it settle before the rest angle's error takes over.",
    )


@register
def fig14_rest_error_grows(s: Study) -> Claim:
    km = s.km_values
    errors = np.array(_final_rest_errors(s))
    upper = km >= 0.5 - 1e-9
    rho = float(spearmanr(km[upper], errors[upper]).statistic)
    return _claim(
        "fig14.rest_error_grows",
        "Fig 14",
        s.rig_plant,
        '§5.2.2: "As k_M increases, the model aids the system in quickly responding to changes in direction, but the '
        'steady-state error at low angles (i.e., low pressures) increases"',
        "Spearman ρ of the final-rest |error| against k_M over k_M ≥ 0.5: yes if ρ ≥ 0.8; partly ρ ≥ 0.5",
        f"ρ = {rho:.2f}; final-rest |error| {errors[upper][0]:.2f}° at {km[upper][0]:g} to "
        f"{errors[upper][-1]:.2f}° at {km[upper][-1]:g}",
        grade(rho >= 0.8, rho >= 0.5),
        "the rest-angle error saturates once the feedforward holds the model's pressure exactly.",
    )


@register
def fig14_pressure_follows(s: Study) -> Claim:
    km = s.km_values
    frac = [_pressure_following(r) for r in s.km_runs]
    rho = float(spearmanr(km, frac).statistic)
    return _claim(
        "fig14.pressure_follows",
        "Fig 14",
        s.rig_plant,
        '§5.2.2: "trials with higher k_M follow the predicted pressure (dotted line) more closely"',
        "Spearman ρ of RMS(P − P_d) against k_M over the sweep: yes if ρ ≤ −0.8; partly ρ ≤ −0.5",
        f"ρ = {rho:.2f}; RMS(P − P_d) / max P_d {frac[0]:.1%} at 0 to {frac[-1]:.1%} at {km[-1]:g}",
        grade(rho <= -0.8, rho <= -0.5),
        "at low angles the feedback fights the model's pressure, so a higher k_M does not close the gap there.",
    )


def _turn_delay_s(r: Run, phase: str, sign: float) -> float:
    """Time from a phase's start until the measured angle has moved 1° in the new direction [s]."""
    res = r.result
    ph = res.trajectory.phase(phase)
    i0 = int(np.searchsorted(res.t, ph.start_s))
    moved = sign * np.degrees(res.theta_measured[i0:] - res.theta_measured[i0]) >= 1.0
    hit = np.flatnonzero(moved)
    return float(res.t[i0 + hit[0]] - ph.start_s) if hit.size else float(res.t[-1] - ph.start_s)


@register
def fig14_faster_turns(s: Study) -> Claim:
    km = s.km_values
    delays = np.array([_turn_delay_s(r, "lift", 1.0) + _turn_delay_s(r, "return", -1.0) for r in s.km_runs])
    rho = float(spearmanr(km, delays).statistic)
    return _claim(
        "fig14.faster_turns",
        "Fig 14",
        s.rig_plant,
        '§5.2.2: "As k_M increases, the model aids the system in quickly responding to changes in direction"',
        "time until the measured angle has moved 1° after the lift and after the return start, summed, against "
        "k_M: yes if Spearman ρ ≤ −0.8; partly ρ ≤ −0.5",
        f"ρ = {rho:.2f}; {delays[0]:.2f} s at k_M = 0 to {delays[-1]:.2f} s at {km[-1]:g}",
        grade(rho <= -0.8, rho <= -0.5),
        "past the optimum a larger k_M does not start the arm sooner: the valve is already fully open at the turns.",
    )
