"""The report's "model vs rig" on an identified twin (issue 21): would the report's verdicts on the arm be
predicted by a model identified from the arm's own runs, and by paper-sim, untouched?

The "rig" is a hidden plant (pamcore/identify/hidden.py through pamcore/twin_tuning.py: `hysteretic` with
8 parameters moved 10-40 %, seed 0): the experimental figures' claims are rerun with it as their plant,
with the twin identified from 4 of its lift-hold-return runs (one more held out), and with paper-sim. A
row whose verdict on the twin differs from the rig's is one the twin would have got wrong; the same for
paper-sim. The simulation figures stay on paper-sim in all three. Judged at the report's first seed, on
the quick study's sweeps (coarser k_I and k_M, fewer stability payloads; Fig 5 as ever) in all three:
three more studies within `pamlab reproduce`'s
5 minutes.
"""

from __future__ import annotations

from dataclasses import dataclass

from app.report.claims import Claim, claims
from app.report.plants import named_plants
from app.report.study import SIM, Study
from pamcore.identify import Identification
from pamcore.plant import PlantParams
from pamcore.twin_tuning import identified_twin

RIG_NAME = "hidden-rig"
TWIN_NAME = "identified-twin"
RIG_SEED = 0


@dataclass(frozen=True)
class Row:
    key: str
    rig: str  # verdict with the hidden plant as the experimental figures' plant
    twin: str
    paper_sim: str
    rig_measured: str
    twin_measured: str
    paper_sim_measured: str


@dataclass(frozen=True)
class TwinVsRig:
    factors: dict[str, float]
    identification: Identification
    rows: list[Row]  # every claim

    @property
    def twin_wrong(self) -> list[Row]:
        return [r for r in self.rows if r.twin != r.rig]

    @property
    def paper_sim_wrong(self) -> list[Row]:
        return [r for r in self.rows if r.paper_sim != r.rig]


def compare(
    seed: int,
    quick: bool = True,
    rig_seed: int = RIG_SEED,
    twin: tuple[PlantParams, dict[str, float], Identification] | None = None,
) -> TwinVsRig:
    """The three studies at seed. twin: (hidden plant, its factors, the identification) instead of
    pamcore.twin_tuning.identified_twin(rig_seed), to judge a given twin."""
    hidden, factors, found = twin if twin is not None else identified_twin(rig_seed)
    with named_plants({RIG_NAME: hidden, TWIN_NAME: found.plant}):
        rig, on_twin, on_paper_sim = (
            claims(Study(quick=quick, seed=seed, sim_plant=SIM, rig_plant=name).run_all())
            for name in (RIG_NAME, TWIN_NAME, SIM)
        )
    return judge(factors, found, rig, on_twin, on_paper_sim)


def judge(
    factors: dict[str, float], found: Identification, rig: list[Claim], twin: list[Claim], paper_sim: list[Claim]
) -> TwinVsRig:
    """Each claim's verdict with the rig, the twin and paper-sim as the experimental plant, side by side."""
    on_twin, on_paper_sim = {c.key: c for c in twin}, {c.key: c for c in paper_sim}
    if not set(on_twin) == set(on_paper_sim) == {c.key for c in rig}:
        raise ValueError("the three studies' claim lists differ")
    rows = [
        Row(
            c.key,
            c.verdict,
            on_twin[c.key].verdict,
            on_paper_sim[c.key].verdict,
            c.measured,
            on_twin[c.key].measured,
            on_paper_sim[c.key].measured,
        )
        for c in rig
    ]
    return TwinVsRig(factors, found, rows)


def section(result: TwinVsRig, seed: int) -> list[str]:
    fit = result.identification.fit
    moved = ", ".join(f"{k} ×{v:.2f}" for k, v in result.factors.items())
    n = len(result.rows)
    lines = [
        "### On an identified twin",
        "",
        f"The rig is a hidden plant: `hysteretic` with {moved} (pamcore/identify/hidden.py, seed {RIG_SEED}). "
        f"A twin was identified from 4 of its lift-hold-return runs (0-45 kg) on the `hysteretic` base: held-out run "
        f"{fit['holdout_angle_rms_deg']:.3f}° / {fit['holdout_pressure_rms_kpa']:.2f} kPa against the base's "
        f"{fit['base_holdout_angle_rms_deg']:.2f}°. The claims rerun with each as the experimental figures' plant, "
        f"at seed {seed} (the quick study's sweeps in all three): "
        f"**on the twin {len(result.twin_wrong)} of {n} verdicts differ from the rig's; on "
        f"paper-sim {len(result.paper_sim_wrong)} of {n}.**",
        "",
    ]
    changed = [r for r in result.rows if r.twin != r.rig or r.paper_sim != r.rig]
    if changed:
        lines += [
            "| claim | rig | twin | paper-sim | measured on the rig | on the twin | on paper-sim |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in changed:
            cells = (r.key, r.rig, r.twin, r.paper_sim, r.rig_measured, r.twin_measured, r.paper_sim_measured)
            lines.append("| " + " | ".join(x.replace("|", "\\|").replace("\n", " ") for x in cells) + " |")
    return [*lines, ""]


def as_json(result: TwinVsRig, seed: int) -> dict[str, object]:
    return {
        "rig": {"hidden_plant_seed": RIG_SEED, "base": "hysteretic", "factors": result.factors},
        "identification": result.identification.as_dict(),
        "seed": seed,
        "twin_differs": [vars(r) for r in result.twin_wrong],
        "paper_sim_differs": [vars(r) for r in result.paper_sim_wrong],
        "rows": len(result.rows),
    }
