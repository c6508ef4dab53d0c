"""Fig 5: the fuzzy gain sweep on the simulation plant."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
    Claim,
    _claim,
    grade,
    register,
)
from app.report.study import Grid, Study


def basin_rise(g: Grid) -> float:
    """How far above the J minimum the worst grid point within ±0.075 in g1 and ±0.15 in h of it lies (a
    fraction). The window is fixed in gain units: one in grid steps would shrink as the grid gets finer."""
    g1, h = g.best("j")
    near = (np.abs(g.x - g1) <= 0.075 + 1e-9)[:, None] & (np.abs(g.y - h) <= 0.15 + 1e-9)[None, :]
    return float(np.max(g.j[near]) / g.j.min() - 1.0)


@register(calibrated=True)  # the fuzzy output universe ±2.5 was chosen so that this optimum appears (model.md §7)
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
        '§4.1.2: "a combined metric that includes characteristics of both individual metrics and returns a new '
        'optimal value ($g_1 = 0.45, h = 0.65$)"',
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

    # in gain units, not grid steps, so that a finer grid does not make two optima "apart"
    def apart(a: tuple[float, float], b: tuple[float, float]) -> bool:
        return abs(a[0] - b[0]) >= 0.15 - 1e-9 or abs(a[1] - b[1]) >= 0.3 - 1e-9

    yes = apart(nu, om) and j != nu and j != om
    return _claim(
        "fig05.separate_optima",
        "Fig 5",
        s.sim_plant,
        '§4.1.2: "the optimal gain set according to the error metric and smoothness metric are different, producing a '
        'combined metric that includes characteristics of both individual metrics and returns a new optimal value"',
        "yes if the ν and ω optima are at least 0.15 apart in g1 or 0.3 in h and the J optimum is neither; "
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
    worst = basin_rise(g)
    return _claim(
        "fig05.flat_basin",
        "Fig 5",
        s.sim_plant,
        '§4.1.2: "the area directly surrounding this minimum is smooth and relatively flat"',
        "yes if every grid point within ±0.075 in g1 and ±0.15 in h of the J optimum has J within 15 % of the "
        "minimum; partly within 30 %",
        f"worst neighbour {worst:.0%} above the minimum",
        grade(worst <= 0.15, worst <= 0.30),
        "J rises steeply within ±0.075 in g1 and ±0.15 in h: the loop's sensitivity near the optimum "
        "is set by the valve's small-opening table, an assumption (docs/model.md §5), and by the measured "
        "angle's noise "
        "left in ω after smoothing.",
    )


@register
def sec41_similar_maps(s: Study) -> Claim:
    g = s.fig9_pid[s.sim_plant, 23.0]
    nu, om, j = g.best("nu"), g.best("omega"), g.best("j")
    sx, sy = g.steps
    apart = abs(nu[0] - om[0]) >= 2 * sx - 1e-9 or abs(nu[1] - om[1]) >= 2 * sy - 1e-9
    return _claim(
        "sec4_1.similar_maps",
        "§4.1",
        s.sim_plant,
        '§4.1.2: "surface contour plots of the performance metrics from fuzzy gain tuning simulations (similar '
        'results were also obtained for the PID controller)"',
        "the PID map (k_P × k_I, 23 kg) shows Fig 5's result: yes if its ν and ω optima lie two or more grid steps "
        "apart and its J optimum is at neither; partly if only the optima lie apart",
        f"PID: ν {nu}, ω {om}, J {j}",
        grade(apart and j not in (nu, om), apart),
        "on the PID map J lands on one metric's optimum or the two optima coincide.",
    )
