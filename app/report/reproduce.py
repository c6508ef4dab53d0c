"""`pamlab reproduce`: the paper's study rerun claim by claim, written as report.md, PNG figures and
report.json (the same claims table, for machines)."""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import numpy as np

from app.report.claims import NO, PARTLY, YES, Claim, claims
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
}


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def claims_table(rows: list[Claim]) -> list[str]:
    lines = [
        "| # | figure | plant | the paper says | criterion (fixed before the run) | this simulation | verdict "
        "| why not |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for k, c in enumerate(rows, 1):
        cells = (str(k), c.figure, c.plant, c.paper, c.criterion, c.measured, f"**{c.verdict}**", c.why or "")
        lines.append("| " + " | ".join(_cell(x) for x in cells) + " |")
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


def _intro(study: Study, counts: Counter[str], total: int, model: str) -> list[str]:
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
        "fuzzy output universe spans ±2.5 before h (docs/model.md §7). Sensor-noise seed 0.",
        "- Every run is scored on the **measured** angle (quantised, noisy), as the rig is; ω on the measured angle "
        "low-passed at 5 Hz. The true angle's RMS error is listed beside it in the run tables.",
        f"- The model's parameters, the corrections to the paper's equations and the reference figures: "
        f'[docs/model.md]({model}); the "§" references below are its sections.',
        "- Each criterion was fixed in code before the runs (app/report/claims/); the tests assert these verdicts "
        "by calling the same functions.",
        "",
        f"**{total} claims: {counts[YES]} yes, {counts[PARTLY]} partly, {counts[NO]} no.**",
        "",
    ]


def write_report(
    out: Path, quick: bool = False, sim_plant: str = SIM, rig_plant: str = RIG, study: Study | None = None
) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    study = study or Study(quick=quick, sim_plant=sim_plant, rig_plant=rig_plant).run_all()
    rows = claims(study)
    counts = Counter(c.verdict for c in rows)
    figures = all_figures(study, out)
    lines = _intro(study, counts, len(rows), model_link(out))
    lines += ["## Claims", "", *claims_table(rows), ""]
    lines += ["## Figures", ""]
    for key, (name, plant, caption) in figures.items():
        lines += [f"### {caption}", "", f"Plant: **{plant}**.", "", f"![{caption}]({name})", ""]
        under = [c for c in rows if _FIGURE_OF_CLAIM[c.key.split(".")[0]] == key]
        lines += [f"- {c.key}: **{c.verdict}**: {c.measured}" + (f" ({c.why})" if c.why else "") for c in under]
        lines += [""]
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
        },
        "fig14": {
            "k_m": study.km_values.tolist(),
            "rms_error_deg": [r.metrics.overall.rms_error_deg for r in study.km_runs],
            "final_rest_error_deg": [r.metrics.phases["final_rest"].steady_state_error_deg for r in study.km_runs],
        },
    }
    (out / "report.json").write_text(json.dumps(json_safe(data), indent=2, allow_nan=False))
    return report
