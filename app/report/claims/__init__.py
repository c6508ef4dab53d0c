"""The paper's claims of §4-5, one row each: its words, our figure, a criterion stated before the number,
and a verdict of yes / partly / no. Every row that is not "yes" says why.

One module per figure (or pair of figures); each claim registers itself with `@register`, and the
report lists them in the order below. A criterion is fixed here, in code, before any run: the report
prints it beside the number it judged, and the tests assert the verdicts by calling these same functions.
"""

from __future__ import annotations

# imported for their registrations, in the report's order
from app.report.claims import fig05, fig06_07, fig08_09, fig10, fig11_12, fig13, fig14, fig15, fig16_sec6
from app.report.claims._base import NO, PARTLY, REGISTRY, YES, Claim, grade, register
from app.report.claims.fig05 import fig5_j_optimum
from app.report.claims.fig14 import fig14_optimum
from app.report.study import Study

MODULES = (fig05, fig06_07, fig08_09, fig10, fig11_12, fig13, fig14, fig15, fig16_sec6)


def claims(study: Study) -> list[Claim]:
    return [c(study) for c in REGISTRY]


__all__ = [
    "MODULES",
    "NO",
    "PARTLY",
    "REGISTRY",
    "YES",
    "Claim",
    "claims",
    "fig5_j_optimum",
    "fig14_optimum",
    "grade",
    "register",
]
