"""`pamlab reproduce`: the paper's study rerun claim by claim, written as report.md, PNG figures and
report.json (the same claims table, for machines)."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import numpy as np

from app.report import beyond, model_vs_rig, twin_vs_rig
from app.report.claims import NO, PARTLY, SEEDS, UNTESTABLE, YES, Claim, claims, evaluate
from app.report.claims.fig05 import basin_rise
from app.report.figures import all_figures, gain_text
from app.report.study import RIG, SIM, Study
from app.simulation import json_safe
from pamcore.plant import nominal_model
from pamcore.statics import fill_time, hold_pressure, max_payload

# which claims sit under which figure of the report
_FIGURE_OF_CLAIM = {
    "fig05": "fig05",
    "fig06": "fig06",
    "fig06_07": "fig07",
    "fig07": "fig07",
    "fig08": "fig08",
    "fig09": "fig08",
    "fig10": "fig10",
    "fig11": "fig11",
    "fig12": "fig12",
    "fig13": "fig13",
    "fig14": "fig14",
    "fig15": "fig15",
    "fig16": "fig16",
    "sec6": "fig16",
    "sec4_1": "fig05",
    "sec3_1_1": "fig10",
    "text": "fig06",
    "conclusions": "fig15",
}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def claims_table(rows: list[Claim]) -> list[str]:
    lines = [
        "| # | figure | plant | the paper says | criterion (fixed before the run) | this simulation (first seed) "
        "| verdict | per seed | why not |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for k, c in enumerate(rows, 1):
        verdict = f"**{c.verdict}**" + (" (calibrated to this figure)" if c.calibrated else "")
        cells = (str(k), c.figure, c.plant, c.paper, c.criterion, c.measured, verdict, _spread(c), c.why or "")
        lines.append("| " + " | ".join(_cell(x) for x in cells) + " |")
    return lines


def _spread(c: Claim) -> str:
    """The verdict at each seed, e.g. 'yes ×4, no ×1 (seed 3)'."""
    if not c.seed_verdicts:
        return "one seed"
    n = Counter(c.seed_verdicts)
    if len(n) == 1:
        return f"{c.verdict} at all {len(c.seed_verdicts)}"
    return ", ".join(
        f"{v} at {', '.join(str(s) for s, w in zip(c.seeds, c.seed_verdicts, strict=True) if w == v)}" for v in n
    )


def _counts_line(rows: list[Claim]) -> str:
    def count(sub: list[Claim]) -> str:
        n = Counter(c.verdict for c in sub)
        text = f"{n[YES]} yes, {n[PARTLY]} partly, {n[NO]} no"
        return text + (f", {n[UNTESTABLE]} not testable in simulation" if n[UNTESTABLE] else "")

    predicted = [c for c in rows if not c.calibrated]
    calibrated = [c for c in rows if c.calibrated]
    return (
        f"**{len(rows)} claims. {len(predicted)} predictions: {count(predicted)}. "
        f"{len(calibrated)} calibrated to their figure (a model constant the paper does not give was chosen so "
        f"that the figure appears; they show agreement, not prediction): {count(calibrated)}.**"
    )


def fig5_convergence(study: Study) -> list[str]:
    """The Fig 5 J optimum on the coarser, the report's and the next finer grid (empty without check_grid)."""
    ladder = study.fig5_ladder
    if not ladder:
        return []
    lines = [
        "| grid g1 × h | step (g1, h) | J optimum (g1, h) | worst J within ±0.075 / ±0.15 of it (fig05.flat_basin) |",
        "|---|---|---|---|",
    ]
    for g in ladder:
        mark = " (this report's)" if g is study.fig5 else ""
        sx, sy = g.steps
        bx, by = g.best("j")
        lines.append(
            f"| {len(g.x)} × {len(g.y)}{mark} | {sx:g}, {sy:g} | {bx:.4g}, {by:.4g} | {basin_rise(g):.0%} above |"
        )
    assert study.fig5 is not None
    here, finer = study.fig5.best("j"), ladder[-1].best("j")
    sx, sy = study.fig5.steps
    moved = abs(finer[0] - here[0]), abs(finer[1] - here[1])
    converged = moved[0] < sx - 1e-9 and moved[1] < sy - 1e-9
    lines += [
        "",
        f"The next finer grid moves the J optimum by {moved[0]:.4g} in g1 and {moved[1]:.4g} in h: "
        + (
            "less than one step of this report's grid, so it is converged."
            if converged
            else f"NOT less than one step ({sx:g}, {sy:g}): the optimum has not converged on this grid."
        ),
    ]
    return lines


def _runs_table(study: Study, plant: str) -> list[str]:
    km_ids = {id(r) for r in study.km_runs}
    lines = [
        "| controller | gains | payload | RMS [deg] | RMS true angle [deg] | max [deg] | lift RMS [deg] | "
        "return RMS [deg] | lift lag [s] | start delay [s] | ν [rad² s] | ω | over/under [deg] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (p, c, m, _), r in sorted(study.runs.items(), key=lambda kv: (kv[0][1], kv[0][2], kv[0][3])):
        if p != plant or id(r) in km_ids:
            continue
        o, ph = r.metrics.overall, r.metrics.phases
        lines.append(
            f"| {c} | {_cell(gain_text(c, r.gains))} | {m:g} kg | {o.rms_error_deg:.2f} | "
            f"{r.true_metrics.overall.rms_error_deg:.2f} | {o.max_error_deg:.2f} | {ph['lift'].rms_error_deg:.2f} | "
            f"{ph['return'].rms_error_deg:.2f} | {o.lag_s:.2f} | {r.metrics.start_delay_s:.2f} | {o.nu:.4f} | "
            f"{o.omega:.3f} | {o.overshoot_deg:.2f} / {o.undershoot_deg:.2f} |"
        )
    return lines


def _statics_lines() -> list[str]:
    model = nominal_model()
    rad90 = np.radians(90.0)
    return [
        "| figure (docs/model.md §6) | reference | measured |",
        "|---|---|---|",
        f"| hold 45 kg at 90° | 0.663 MPa | {hold_pressure(model, rad90, 45.0) / 1e6:.3f} MPa |",
        f"| largest payload at 90° | 59.4 kg | {max_payload(model, rad90):.1f} kg |",
        f"| full-open fill t63 at 0° | 126 ms | {fill_time(model, 0.0, 5.0, 0.0, 0.83e6) * 1e3:.0f} ms |",
    ]


MODEL_DOC = Path(__file__).resolve().parents[2] / "docs" / "model.md"


def model_link(out: Path) -> str:
    """The repository's model page as a link that works from the report's folder."""
    return os.path.relpath(MODEL_DOC, out.resolve())


def _intro(study: Study, rows: list[Claim], model: str) -> list[str]:
    seeds = rows[0].seeds if rows and rows[0].seeds else (study.seed,)
    return [
        "# pamlab: the paper's study, claim by claim",
        "",
        "Robinson, Kothera & Wereley, *Control of a Heavy-Lift Robotic Manipulator with Pneumatic Artificial "
        "Muscles* (Actuators 2014), §4-5, rerun in simulation by `pamlab reproduce`"
        + (" (quick: coarser k_I and k_M sweeps)" if study.quick else "")
        + ".",
        "",
        f"- The simulation figures (5-7) run on **{study.sim_plant}**, the experimental figures (8-16) on "
        f"**{study.rig_plant}** (docs/model.md §2.3; `{SIM}` is the plant of §2.1, `{RIG}` adds the larger "
        "low-pressure force deficit the paper blames for its experimental differences). Each figure names its plant.",
        "- Trajectory: lift-hold-return 10° → 80° → 10°, 5-s segments (25 s). Gains act on the error in rad; the "
        "fuzzy output universe spans ±2.5 before h (docs/model.md §7). "
        f"Every claim is judged at sensor-noise seeds {', '.join(map(str, seeds))}: its verdict is the one they agree "
        'on, "partly" (depends on the seed) when they do not; the figures, run tables and the measured column show '
        f"seed {study.seed}.",
        "- Every run is scored on the **measured** angle (quantised, noisy), as the rig is; ω on the measured angle "
        "low-passed at 5 Hz. The true angle's RMS error is listed beside it in the run tables.",
        f"- The model's parameters, the corrections to the paper's equations and the reference figures: "
        f'[docs/model.md]({model}); the "§" references below are its sections.',
        "- Each criterion was fixed in code before the runs (app/report/claims/); the tests assert these verdicts "
        "by calling the same functions.",
        "",
        _counts_line(rows),
        "",
    ]


def write_report(
    out: Path,
    quick: bool = False,
    sim_plant: str = SIM,
    rig_plant: str = RIG,
    study: Study | None = None,
    rows: list[Claim] | None = None,
    seeds: tuple[int, ...] = SEEDS,
    extras: bool | None = None,
) -> Path:
    """Run the study at every seed (or take a study and its rows) and write report.md, the PNGs and
    report.json into out. extras (by default: when the study is run here) adds the "beyond the paper"
    and "model vs rig" sections."""
    out.mkdir(parents=True, exist_ok=True)
    extras = study is None if extras is None else extras
    if study is None:
        study, rows = evaluate(seeds, quick, sim_plant, rig_plant)
    elif rows is None:
        rows = claims(study)
    run_seeds = tuple(rows[0].seeds) if rows and rows[0].seeds else (study.seed,)
    extra_lines: list[str] = []
    extra_data: dict[str, object] = {}
    if extras:
        b, targets = beyond.evaluate(run_seeds, (study.sim_plant, study.rig_plant))
        changes = model_vs_rig.compare(rows, study.seed, quick)
        twin = twin_vs_rig.compare(study.seed)
        extra_lines = [
            *beyond.section(b, targets),
            *model_vs_rig.section(changes, len(rows), study.seed, study.rig_plant),
            *twin_vs_rig.section(twin, study.seed),
        ]
        extra_data = {
            "beyond_the_paper": beyond.as_json(b, targets),
            "model_vs_rig": {
                "plant": model_vs_rig.ALTERNATIVE,
                "instead_of": study.rig_plant,
                "seed": study.seed,
                "changed": [vars(ch) for ch in changes],
                "identified_twin": twin_vs_rig.as_json(twin, study.seed),
            },
        }
    counts = Counter(c.verdict for c in rows)
    figures = all_figures(study, out)
    lines = _intro(study, rows, model_link(out))
    lines += ["## Claims", "", *claims_table(rows), ""]
    lines += ["## Figures", ""]
    for key, (name, plant, caption) in figures.items():
        lines += [f"### {caption}", "", f"Plant: **{plant}**.", "", f"![{caption}]({name})", ""]
        if key == "fig05":
            lines += [*fig5_convergence(study), ""]
        if key == "fig10" and study.hold_variants:
            lines += [
                f"PID's hold limit cycle (k_P 1.4, k_I 2.5, 23 kg, {study.rig_plant}): peak-to-peak of the measured "
                "angle over the last 3 s of the hold, with one suspected cause changed at a time "
                "(docs/model.md §7):",
                "",
                "| change | peak-to-peak [deg] |",
                "|---|---|",
                *(f"| {name} | {v:.2f} |" for name, v in study.hold_variants.items()),
                "",
            ]
        under = [c for c in rows if _FIGURE_OF_CLAIM[c.key.split(".")[0]] == key]
        lines += [f"- {c.key}: **{c.verdict}**: {c.measured}" + (f" ({c.why})" if c.why else "") for c in under]
        lines += [""]
    lines += extra_lines
    for plant in dict.fromkeys((study.sim_plant, study.rig_plant)):
        lines += [f"## Every run on {plant}", "", *_runs_table(study, plant), ""]
    lines += ["## Statics of the parameter set", "", *_statics_lines(), ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    g5 = study.fig5
    assert g5 is not None
    data = {
        "plants": {"simulation_figures": study.sim_plant, "experimental_figures": study.rig_plant},
        "counts": dict(counts),
        "counts_predicted": dict(Counter(c.verdict for c in rows if not c.calibrated)),
        "counts_calibrated": dict(Counter(c.verdict for c in rows if c.calibrated)),
        "seeds": list(rows[0].seeds) if rows and rows[0].seeds else [study.seed],
        "claims": [c.as_dict() for c in rows],
        "runs": {
            f"{c}@{m:g}kg on {p} ({gain_text(c, r.gains)})": {
                **r.metrics.as_dict(),
                "true_angle": r.true_metrics.overall.as_dict(),
            }
            for (p, c, m, _), r in study.runs.items()
        },
        "fig05": {
            "g1": g5.x.tolist(),
            "h": g5.y.tolist(),
            "J": g5.j.tolist(),
            "optimum": {m: g5.best(m) for m in ("nu", "omega", "j")},
            "grid_convergence": [
                {"g1_step": g.steps[0], "h_step": g.steps[1], "shape": [len(g.x), len(g.y)], "j_optimum": g.best("j")}
                for g in study.fig5_ladder
            ],
        },
        "pid_hold_cycle_deg": study.hold_variants,
        "fig14": {
            "k_m": study.km_values.tolist(),
            "rms_error_deg": [r.metrics.overall.rms_error_deg for r in study.km_runs],
            "final_rest_error_deg": [r.metrics.phases["final_rest"].steady_state_error_deg for r in study.km_runs],
        },
        **extra_data,
    }
    (out / "report.json").write_text(json.dumps(json_safe(data), indent=2, allow_nan=False))
    return report
