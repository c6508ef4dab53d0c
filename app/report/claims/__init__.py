"""The paper's claims of §4-5, one row each: its words, our figure, a criterion stated before the number,
and a verdict of yes / partly / no. Every row that is not "yes" says why.

One module per figure (or pair of figures); each claim registers itself with `@register`, and the
report lists them in the order below. A criterion is fixed here, in code, before any run: the report
prints it beside the number it judged, and the tests assert the verdicts by calling these same functions.
"""

from __future__ import annotations

# imported for their registrations, in the report's order
from app.report.claims import (
    fig05,
    fig06_07,
    fig08_09,
    fig10,
    fig11_12,
    fig13,
    fig14,
    fig15,
    fig16_sec6,
    sections,
)
from app.report.claims._base import NO, PARTLY, REGISTRY, UNTESTABLE, YES, Claim, grade, over_seeds, register
from app.report.claims.fig05 import fig5_j_optimum
from app.report.claims.fig14 import fig14_optimum
from app.report.study import RIG, SIM, Study

MODULES = (fig05, fig06_07, fig08_09, fig10, fig11_12, fig13, fig14, fig15, fig16_sec6, sections)
SEEDS = (0, 1, 2, 3, 4)  # every claim is judged at each; the sensor noise is all that differs


def claims(study: Study) -> list[Claim]:
    """Every registered claim on one study (one seed)."""
    return [c(study) for c in REGISTRY]


def evaluate(
    seeds: tuple[int, ...] = SEEDS, quick: bool = False, sim_plant: str = SIM, rig_plant: str = RIG
) -> tuple[Study, list[Claim]]:
    """Run the study at each seed and judge every claim over them; returns the first seed's study (the
    report's figures and run tables) and the rows. Only one seed's runs are held at a time after the first."""
    first: Study | None = None
    per_seed = []
    for seed in seeds:
        # the first seed also runs Fig 5 on the coarser and the next finer grid, to show convergence
        check = first is None and not quick
        study = Study(quick=quick, seed=seed, check_grid=check, sim_plant=sim_plant, rig_plant=rig_plant).run_all()
        per_seed.append(claims(study))
        first = first or study
    assert first is not None
    return first, over_seeds(tuple(seeds), per_seed)


__all__ = [
    "MODULES",
    "NO",
    "PARTLY",
    "REGISTRY",
    "SEEDS",
    "UNTESTABLE",
    "YES",
    "Claim",
    "claims",
    "evaluate",
    "fig5_j_optimum",
    "fig14_optimum",
    "grade",
    "over_seeds",
    "register",
]
