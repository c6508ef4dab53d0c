"""`pamlab reproduce`: the study rerun in simulation, written as report.md with PNG figures."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from app.report.study import COMBINED_FUZZY, FIG14_FUZZY, Run, Study
from app.simulation import json_safe
from pamcore.plant import nominal_model
from pamcore.statics import fill_time, hold_pressure, max_payload

DEG = np.degrees


def _angle_axes(ax: plt.Axes, r: Run, label: str, desired: bool = True) -> None:
    res = r.result
    if desired:
        ax.plot(res.t, DEG(res.theta_desired), "k--", lw=1, label="desired")
    ax.plot(res.t, DEG(res.theta), lw=1.2, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("angle [deg]")
    ax.grid(alpha=0.3)


def _save(fig: plt.Figure, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _fig_payloads(
    study: Study,
    controller: str,
    payloads: tuple[float, ...],
    out: Path,
    name: str,
    title: str,
    pressure: bool,
) -> str:
    rows = 2 if pressure else 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 3.2 * rows), squeeze=False)
    for k, payload in enumerate(payloads):
        r = study.get(controller, payload)
        _angle_axes(axes[0, 0], r, f"{payload:g} kg", desired=k == 0)
        if pressure:
            line = axes[1, 0].plot(r.result.t, r.result.pressure_gauge / 1e3, lw=1.2, label=f"{payload:g} kg")
            axes[1, 0].plot(r.result.t, r.result.pressure_desired / 1e3, ":", color=line[0].get_color(), lw=1)
    axes[0, 0].set_title(title)
    axes[0, 0].legend(fontsize=8)
    if pressure:
        axes[1, 0].set_ylabel("pressure [kPa gauge] (dotted: model P_d)")
        axes[1, 0].set_xlabel("time [s]")
        axes[1, 0].grid(alpha=0.3)
    return _save(fig, out, name)


def _fig5(study: Study, out: Path) -> str:
    sweep = study.sweep
    assert sweep is not None
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    # log10: each metric spans two decades over the grid, and the optimum sits in the lowest one
    for ax, values, label in zip(axes, (sweep.nu, sweep.omega, sweep.j), ("ν [rad² s]", "ω", "J"), strict=True):
        cs = ax.contourf(sweep.h, sweep.g1, np.log10(values), levels=14, cmap="viridis")
        label = f"log10 {label}"
        fig.colorbar(cs, ax=ax)
        ax.plot(sweep.best_h, sweep.best_g1, "r*", ms=12)
        ax.plot(0.65, 0.45, "wx", ms=9)
        ax.set_xlabel("h")
        ax.set_ylabel("g1")
        ax.set_title(f"{label} (fuzzy, 23 kg, g2 = 0.6)")
    return _save(fig, out, "fig05_fuzzy_sweep.png")


def _fig14(study: Study, out: Path) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(12, 3.6))
    for km, r in zip(study.km_values, study.km_runs, strict=True):
        axes[0].plot(r.result.t, DEG(r.result.theta), lw=1, label=f"k_M = {km:g}")
    axes[0].plot(study.km_runs[0].result.t, DEG(study.km_runs[0].result.theta_desired), "k--", lw=1)
    axes[0].legend(fontsize=7)
    axes[0].set_xlabel("time [s]")
    axes[0].set_ylabel("angle [deg]")
    axes[0].grid(alpha=0.3)
    rms = [r.metrics.overall.rms_error_deg for r in study.km_runs]
    axes[1].plot(study.km_values, rms, "o-")
    axes[1].set_xlabel("k_M [1/s]")
    axes[1].set_ylabel("RMS error over 25 s [deg]")
    axes[1].grid(alpha=0.3)
    axes[0].set_title("Fig 14: ff + fuzzy, 23 kg, varying k_M")
    return _save(fig, out, "fig14_km_sweep.png")


def _fig15(study: Study, out: Path) -> str:
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for k, c in enumerate(("pid", "fuzzy", "ff+pid", "ff+fuzzy")):
        _angle_axes(ax, study.get(c, 11.0), c, desired=k == 0)
    ax.legend(fontsize=8)
    ax.set_title("Fig 15: all four controllers, 11 kg")
    return _save(fig, out, "fig15_all_four.png")


def _fig16(study: Study, out: Path) -> str:
    d = study.disturbance
    assert d is not None
    fig, ax = plt.subplots(figsize=(8, 3.6))
    _angle_axes(ax, d.run, "ff + pid")
    ax2 = ax.twinx()
    ax2.plot(d.run.result.t, d.run.result.payload_kg, "r:", lw=1)
    ax2.set_ylabel("payload [kg]", color="r")
    ax.set_title("Fig 16: 27 kg added and removed at hold")
    return _save(fig, out, "fig16_payload_step.png")


def _fig10_windup(study: Study, out: Path) -> str:
    fig, ax = plt.subplots(figsize=(8, 3.6))
    _angle_axes(ax, study.windup["off"], "PID, integral unbounded")
    _angle_axes(ax, study.windup["bounded"], "PID, |k_I ∫e| ≤ 0.3 V", desired=False)
    ax.legend(fontsize=8)
    ax.set_title("Fig 10 detail: PID at 34 kg, integrator windup on the return")
    return _save(fig, out, "fig10_windup.png")


def _metrics_table(study: Study) -> list[str]:
    lines = [
        "| controller | payload | RMS [deg] | max [deg] | lift RMS [deg] | lag [s] | ν [rad² s] | ω | "
        "undershoot [deg] |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (c, p), r in sorted(study.payload_runs.items()):
        m = r.metrics.overall
        lines.append(
            f"| {c} | {p:g} kg | {m.rms_error_deg:.2f} | {m.max_error_deg:.2f} | "
            f"{r.metrics.phases['lift'].rms_error_deg:.2f} | {m.lag_s:.2f} | {m.nu:.4f} | {m.omega:.3f} | "
            f"{m.undershoot_deg:.2f} |"
        )
    return lines


def _statics_lines() -> list[str]:
    model = nominal_model()
    rad90 = np.radians(90.0)
    return [
        "| figure (physics.md §6) | reference | measured |",
        "|---|---|---|",
        f"| hold 45 kg at 90° | 0.663 MPa | {hold_pressure(model, rad90, 45.0) / 1e6:.3f} MPa |",
        f"| largest payload at 90° | 59.4 kg | {max_payload(model, rad90):.1f} kg |",
        f"| full-open fill t63 at 0° | 126 ms | {fill_time(model, 0.0, 5.0, 0.0, 0.83e6) * 1e3:.0f} ms |",
    ]


def write_report(out: Path, quick: bool = False) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    study = Study(quick=quick).run_all()
    findings = study.findings()
    figures = {
        "fig05": _fig5(study, out),
        "fig06": _fig_payloads(
            study,
            "ff+fuzzy",
            (11.0, 23.0, 45.0),
            out,
            "fig06_ff_fuzzy.png",
            f"Fig 6: feedforward + fuzzy {COMBINED_FUZZY}, k_M = 0.5",
            True,
        ),
        "fig07": _fig_payloads(
            study,
            "ff+pid",
            (11.0, 23.0, 45.0),
            out,
            "fig07_ff_pid.png",
            "Fig 7: feedforward + PID (k_P 5, k_I 2), k_M = 0.5",
            True,
        ),
        "fig10": _fig_payloads(
            study,
            "pid",
            (11.0, 23.0, 34.0),
            out,
            "fig10_pid.png",
            "Fig 10: PID alone (k_P 1.4, k_I 2.5)",
            False,
        ),
        "fig10_windup": _fig10_windup(study, out),
        "fig11": _fig_payloads(
            study,
            "fuzzy",
            (11.0, 23.0, 34.0),
            out,
            "fig11_fuzzy.png",
            "Fig 11: fuzzy alone (g1 0.45, g2 0.6, h 0.65)",
            False,
        ),
        "fig14": _fig14(study, out),
        "fig15": _fig15(study, out),
        "fig16": _fig16(study, out),
    }
    lines = [
        "# pamlab: the paper's study rerun in simulation",
        "",
        "Robinson, Kothera & Wereley, *Control of a Heavy-Lift Robotic Manipulator with Pneumatic Artificial "
        "Muscles* (Actuators 2014), rerun on pamlab's default plant (physics.md, with the deliberate plant/model "
        "mismatch of §2.1) and the default lift-hold-return (10° → 80° → 10°, 5-s segments). Gains act on the "
        "error in rad. Sensor noise seed 0. Generated by `pamlab reproduce`.",
        "",
        "## Findings: paper vs this simulation",
        "",
        "| figure | claim | paper | measured here | holds |",
        "|---|---|---|---|---|",
    ]
    lines += [f"| {f.figure} | {f.claim} | {f.paper} | {f.measured} | {'yes' if f.holds else 'no'} |" for f in findings]
    lines += ["", "## Statics of the parameter set", "", *_statics_lines()]
    lines += ["", "## Every run at the paper's gains", "", *_metrics_table(study)]
    captions = {
        "fig05": "Fig 5 — ν, ω and J over g1 × h (red star: optimum here; white cross: the paper's 0.45/0.65).",
        "fig06": "Fig 6 — feedforward + fuzzy at three payloads, angle and pressure (dotted: model P_d).",
        "fig07": "Fig 7 — feedforward + PID at three payloads.",
        "fig10": "Fig 10 — PID alone at 11/23/34 kg: note the undershoot after the return.",
        "fig10_windup": "Fig 10 detail — bounding the integral term.",
        "fig11": "Fig 11 — fuzzy alone at 11/23/34 kg: the lift lags, no overshoot.",
        "fig14": f"Fig 14 — k_M sweep with fuzzy feedback {FIG14_FUZZY}.",
        "fig15": "Fig 15 — all four controllers at 11 kg.",
        "fig16": "Fig 16 — 27 kg added over 2 s during the hold and removed 10 s later.",
    }
    lines += ["", "## Figures", ""]
    for key, name in figures.items():
        lines += [f"### {captions[key]}", "", f"![{key}]({name})", ""]
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    data = {
        "findings": [f.__dict__ for f in findings],
        "runs": {f"{c}@{p:g}kg": r.metrics.as_dict() for (c, p), r in study.payload_runs.items()},
        "fig05": {
            "g1": study.sweep.g1.tolist(),
            "h": study.sweep.h.tolist(),
            "J": study.sweep.j.tolist(),
            "best_g1": study.sweep.best_g1,
            "best_h": study.sweep.best_h,
        }
        if study.sweep
        else None,
        "fig14": {
            "k_m": study.km_values.tolist(),
            "rms_error_deg": [r.metrics.overall.rms_error_deg for r in study.km_runs],
        },
    }
    (out / "figures.json").write_text(json.dumps(json_safe(data), indent=2))
    return report
