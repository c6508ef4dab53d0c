"""Figs 8-9: the PID gain sweeps, on the rig stand-in and the simulation plant."""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from app.report.claims._base import (
    Claim,
    _claim,
    grade,
    register,
)
from app.report.study import (
    EXPERIMENT_PAYLOADS,
    Grid,
    Study,
)
from pamcore.metrics import combined_score


def _fig8_subset(g: Grid) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The two k_P rows of Fig 8 (1.4 and 2.6), with J normalised over them alone."""
    rows = [int(np.argmin(np.abs(g.x - v))) for v in (1.4, 2.6)]
    nu, om = g.nu[rows], g.omega[rows]
    return g.x[rows], nu, om, combined_score(nu, om)


def _arg(values: np.ndarray, kp: np.ndarray, ki: np.ndarray) -> tuple[float, float]:
    i, k = np.unravel_index(int(np.argmin(values)), values.shape)
    return float(kp[i]), float(ki[k])


@register
def fig8_metrics_disagree(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    kp, nu, om, _ = _fig8_subset(g)
    best_nu, best_om = _arg(nu, kp, g.y), _arg(om, kp, g.y)
    return _claim(
        "fig08.metrics_disagree",
        "Fig 8",
        s.rig_plant,
        '§5.1.2: "each gives a best response (minimum value) with a different value of k_P , and that minimum metric '
        'value occurs at a different gain value of k_I"',
        "on k_P ∈ {1.4, 2.6} × the k_I sweep (23 kg): yes if the ν and ω optima differ in k_P and in k_I; "
        "partly if they differ in one",
        f"ν best (k_P, k_I) = {best_nu}; ω best {best_om}",
        grade(
            best_nu[0] != best_om[0] and best_nu[1] != best_om[1],
            best_nu != best_om,
        ),
        "the smoothness metric here prefers the same proportional gain as the error metric.",
    )


@register
def fig8_combined_best(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    kp, _, _, j = _fig8_subset(g)
    best = _arg(j, kp, g.y)
    near_ki = abs(best[1] - 2.5) <= 0.5 + 1e-9
    return _claim(
        "fig08.combined_best",
        "Fig 8",
        s.rig_plant,
        '§5.1.2: "the best overall closed-loop response with respect to these metrics and weights occurs when $k_P = '
        '1.4$ and $k_I = 2.5$"',
        "yes if the J optimum over k_P ∈ {1.4, 2.6} is k_P = 1.4 with k_I within ±0.5 of 2.5; "
        "partly if one of the two holds",
        f"J best (k_P, k_I) = {best}",
        grade(best[0] == 1.4 and near_ki, best[0] == 1.4 or near_ki),
        "J prefers a smaller k_I than the paper's 2.5: the rig's friction and payload swing, which shape its k_I "
        "optimum, are not in the model.",
    )


@register
def fig8_best_error_oscillates(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    _, nu, om, j = _fig8_subset(g)
    picks = {name: np.unravel_index(int(np.argmin(m)), m.shape) for name, m in (("ν", nu), ("ω", om), ("J", j))}
    omega_at = {name: float(om[idx]) for name, idx in picks.items()}
    return _claim(
        "fig08.best_error_oscillates",
        "Fig 8",
        s.rig_plant,
        '§5.1.2: "“Best Error” follows the “Desired Angle” the closest, but it also has the largest oscillations"',
        "yes if, of the ν-, ω- and J-best runs, the ν-best has the largest ω",
        "ω of the best runs: " + ", ".join(f"{k} {v:.3f}" for k, v in omega_at.items()),
        grade(omega_at["ν"] >= max(omega_at.values())),
        "the least-error PID run here is also smooth: the model has less stick-slip than the rig.",
    )


@register
def fig8_smooth_and_combined_close(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    kp, _, om, j = _fig8_subset(g)
    best_om, best_j = _arg(om, kp, g.y), _arg(j, kp, g.y)
    a, b = (s.get(s.rig_plant, "pid", 23.0, {"k_p": x, "k_i": y}) for x, y in (best_om, best_j))
    diff = float(np.degrees(np.sqrt(np.mean((a.result.theta_measured - b.result.theta_measured) ** 2))))
    return _claim(
        "fig08.smooth_and_combined_close",
        "Fig 8",
        s.rig_plant,
        '§5.1.2: "“Best Smoothness” and “Best Combined” are much closer to each other"',
        "the ω-best and J-best runs of k_P ∈ {1.4, 2.6} × k_I (23 kg): yes if their measured angle traces differ "
        "by less than 1° RMS; partly 2°",
        f"ω best {best_om}, J best {best_j}: RMS difference {diff:.2f}°",
        grade(diff < 1.0, diff < 2.0),
        "the two picks lie on different k_P rows, whose responses differ on the lift.",
    )


@register
def fig8_second_minimum(s: Study) -> Claim:
    g = s.pid[s.rig_plant]
    kp, _, _, j = _fig8_subset(g)
    row = j[int(np.argmin(np.abs(kp - 1.4)))]
    ki = g.y
    local = [k for k in range(1, len(row) - 1) if row[k] < row[k - 1] and row[k] < row[k + 1]]
    if len(row) > 1 and row[-1] < row[-2]:
        local.append(len(row) - 1)
    glob = int(np.argmin(row))
    second = [k for k in local if k != glob]
    near = [k for k in second if abs(ki[k] - 3.0) <= 0.5 + 1e-9]
    return _claim(
        "fig08.second_minimum",
        "Fig 8",
        s.rig_plant,
        '§5.1.2: "the other local minimum in Figure 8c, ($k_P = 1.4, k_I = 3.0$)"',
        "J over k_I on the k_P = 1.4 row (normalised over k_P ∈ {1.4, 2.6}): yes if it has a local minimum besides "
        "its lowest one with k_I within ±0.5 of 3.0; partly if it has a second local minimum elsewhere",
        "J at k_P 1.4: " + ", ".join(f"{k:g}: {v:.2f}" for k, v in zip(ki, row, strict=True)),
        grade(bool(near), bool(second)),
        "J falls or rises monotonically on either side of its one minimum on that row.",
    )


def _interior(g: Grid, at: tuple[float, float]) -> bool:
    return bool(g.x[0] < at[0] < g.x[-1] and g.y[0] < at[1] < g.y[-1])


@register
def fig9_sim_predicts_gains(s: Study) -> Claim:
    cases, agree, on_edge = [], [], []
    for name, grids, tol in (("PID", s.fig9_pid, (0.4, 1.0)), ("fuzzy", s.fig9_fuzzy, (0.15, 0.3))):
        for payload in EXPERIMENT_PAYLOADS:
            gs, gr = grids[s.sim_plant, payload], grids[s.rig_plant, payload]
            a, b = gs.best("j"), gr.best("j")
            edge = not (_interior(gs, a) and _interior(gr, b))
            on_edge.append(edge)
            agree.append(not edge and abs(a[0] - b[0]) <= tol[0] + 1e-9 and abs(a[1] - b[1]) <= tol[1] + 1e-9)
            cases.append(f"{name} {payload:g} kg {a} vs {b}" + (" (edge)" if edge else ""))
    n = sum(agree)
    return _claim(
        "fig09.sim_predicts_gains",
        "Fig 9",
        f"{s.sim_plant} vs {s.rig_plant}",
        '§5.1.2: "the experimentally determined optimal gains are fairly similar to the optimal gains predicted by '
        'the simulation model"',
        "J-optimal gains on the two plants, PID (k_P 0.2-2.6 × k_I) and fuzzy (g1 × h, g2 0.3) at 11, 23 and 34 kg: "
        "yes if in all 6 cases both optima are inside the grid (not on its edge) and within 0.4 in k_P and 1.0 "
        "in k_I (fuzzy: 0.15 in g1, 0.3 in h); partly in 4. The two plants differ only in p_lo, so this tests how "
        "far the deficit moves the optimum, not the model against the rig",
        "; ".join(cases),
        grade(n == 6, n >= 4),
        "an optimum on the grid's edge, or one that moves with the low-pressure deficit (the only difference of "
        "the two plants), does not count as a prediction.",
    )


def _profile(g: Grid, along: str) -> np.ndarray:
    """J along one gain of a map: at each value of it, the best J over the other gain."""
    return g.j.min(axis=1) if along == g.x_name else g.j.min(axis=0)


def trend_agreement(sim: Grid, rig: Grid, along: str) -> float:
    """Spearman ρ between the two plants' J profiles along one gain (0 where a profile is flat)."""
    rho = float(spearmanr(_profile(sim, along), _profile(rig, along)).statistic)
    return rho if np.isfinite(rho) else 0.0


@register
def fig9_trends(s: Study) -> Claim:
    gh = s.fig9_fuzzy[s.sim_plant, 23.0], s.fig9_fuzzy[s.rig_plant, 23.0]
    g2 = s.fig9_g2[s.sim_plant], s.fig9_g2[s.rig_plant]
    rho = {
        "g1 (g1 × h)": trend_agreement(*gh, "g1"),
        "h": trend_agreement(*gh, "h"),
        "g1 (g1 × g2)": trend_agreement(*g2, "g1"),
        "g2": trend_agreement(*g2, "g2"),
    }
    h_better, g2_better = rho["h"] > rho["g1 (g1 × h)"], rho["g2"] > rho["g1 (g1 × g2)"]
    return _claim(
        "fig09.trends",
        "Fig 9",
        f"{s.sim_plant} vs {s.rig_plant}",
        '§5.1.2: "Both g_2 and h follow experimental trends better" (than g1, of the fuzzy gains)',
        "fuzzy alone at 23 kg; a gain's trend is J at each of its values, best over the other gain; its agreement is "
        "Spearman ρ between the two plants' trends: on the g1 × h map (g2 0.3) and the g1 × g2 map (h 0.7), yes if "
        "h's ρ exceeds g1's and g2's ρ exceeds g1's; partly if one does. The two plants differ only in p_lo: this "
        "tests whether the deficit disturbs g1's trend more, not the model against the rig",
        "ρ " + ", ".join(f"{k} {v:.2f}" for k, v in rho.items()),
        grade(h_better and g2_better, h_better or g2_better),
        "g1's trend agrees between the two plants as well as or better than the other gain's.",
    )
