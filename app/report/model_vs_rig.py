"""The report's "model vs rig" section: which of the paper's claims change verdict when the experimental
figures' plant is the `hysteretic` preset (pamcore/hysteresis.py: hysteresis with memory, issue 21) instead
of rig-like.

Judged at the report's first seed only (one more full study; the five-seed table stays the reference), and
against the rig-like rows' verdict at that same seed, so that a seed flip is not read as a model change.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.report.claims import Claim, claims
from app.report.study import SIM, Study

ALTERNATIVE = "hysteretic"


@dataclass(frozen=True)
class Change:
    key: str
    reference: str  # verdict on the report's rig plant, at the seed
    alternative: str  # verdict with the alternative plant
    reference_measured: str
    alternative_measured: str


def compare(rows: list[Claim], seed: int, quick: bool = False, plant: str = ALTERNATIVE) -> list[Change]:
    """Rerun the study with plant as the experimental figures' plant and list every row whose verdict
    differs from rows' verdict at seed (rows: the report's, taken over seeds that include it)."""
    return changed(rows, claims(Study(quick=quick, seed=seed, sim_plant=SIM, rig_plant=plant).run_all()), seed)


def changed(rows: list[Claim], alternative: list[Claim], seed: int) -> list[Change]:
    """The rows whose verdict at seed differs from the alternative study's row of the same key."""
    other = {c.key: c for c in alternative}
    if set(other) != {c.key for c in rows}:
        raise ValueError("the two studies' claim lists differ")
    out = []
    for c in rows:
        at = c.seeds.index(seed) if seed in c.seeds else None
        verdict = c.seed_verdicts[at] if at is not None else c.verdict
        measured = c.seed_measured[at] if at is not None else c.measured
        o = other[c.key]
        if o.verdict != verdict:
            out.append(Change(c.key, verdict, o.verdict, measured, o.measured))
    return out


def section(changes: list[Change], n_rows: int, seed: int, reference_plant: str, plant: str = ALTERNATIVE) -> list[str]:
    lines = [
        "## Model vs rig",
        "",
        f"The paper's claims rerun with **{plant}** (hysteresis with memory, pamcore/hysteresis.py) as the "
        f"experimental figures' plant instead of **{reference_plant}**, at seed {seed}: "
        f"**{len(changes)} of {n_rows} rows change verdict.** A row that changes depends on how the model treats "
        "hysteresis, which the paper names as its first future work; one that does not is robust to it.",
        "",
    ]
    if changes:
        lines += [
            f"| claim | {reference_plant} | {plant} | measured on {reference_plant} | measured on {plant} |",
            "|---|---|---|---|---|",
        ]
        for ch in changes:
            cells = (ch.key, ch.reference, ch.alternative, ch.reference_measured, ch.alternative_measured)
            lines.append("| " + " | ".join(x.replace("|", "\\|") for x in cells) + " |")
    return [*lines, ""]
