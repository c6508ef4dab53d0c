"""Figs 8-9: the PID gain sweeps, on the rig stand-in and the simulation plant."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
    Claim,
    _claim,
    grade,
    register,
)
from app.report.study import (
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
        "the combined metric is best at k_P = 1.4, k_I = 2.5",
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
        "'Best Error' follows the desired angle closest but has the largest oscillations",
        "yes if, of the ν-, ω- and J-best runs, the ν-best has the largest ω",
        "ω of the best runs: " + ", ".join(f"{k} {v:.3f}" for k, v in omega_at.items()),
        grade(omega_at["ν"] >= max(omega_at.values())),
        "the least-error PID run here is also smooth: the model has less stick-slip than the rig.",
    )


@register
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
