"""Fig 5: the fuzzy gain sweep on the simulation plant."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
    Claim,
    _claim,
    grade,
    register,
)
from app.report.study import (
    Study,
)


@register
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


@register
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


@register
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
