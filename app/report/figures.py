"""The report's figures: each one the paper's, redrawn from the study's runs.

Titles and legends are plain text built from the runs themselves (their gains, plants and payloads);
every marker's meaning is in a legend on the image.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from app.report.study import (
    EXPERIMENT_PAYLOADS,
    FIG6_FF_FUZZY,
    FIG7_FF_PID,
    FIG13_FF_FUZZY,
    SIMULATION_PAYLOADS,
    Run,
    Study,
)

DEG = np.degrees
_HEADLINE = {
    "pid": ("k_p", "k_i", "k_d", "integral_limit_v"),
    "fuzzy": ("g1", "g2", "h"),
    "ff": ("k_m",),
    "ff+pid": ("k_p", "k_i", "k_d", "integral_limit_v", "k_m"),
    "ff+fuzzy": ("g1", "g2", "h", "k_m"),
}
_LABEL = {"k_p": "k_P", "k_i": "k_I", "k_d": "k_D", "k_m": "k_M", "integral_limit_v": "|k_I ∫e| ≤"}


def gain_text(controller: str, gains: dict[str, float]) -> str:
    """The gains a reader compares with the paper's, as the run reports them: 'g1 0.4, g2 0.3, h 0.7, k_M 1'."""
    parts = []
    for name in _HEADLINE[controller]:
        value = gains[name]
        if name == "integral_limit_v":
            if math.isfinite(value):
                parts.append(f"{_LABEL[name]} {value:g} V")
            continue
        parts.append(f"{_LABEL.get(name, name)} {value:g}")
    return ", ".join(parts)


def run_caption(r: Run) -> str:
    return f"{r.result.controller} ({gain_text(r.result.controller, r.gains)})"


def _save(fig: plt.Figure, out: Path, name: str) -> str:
    fig.tight_layout()
    fig.savefig(out / name, dpi=110)
    plt.close(fig)
    return name


def _angles(ax: plt.Axes, runs: list[Run], labels: list[str]) -> None:
    ax.plot(runs[0].result.t, DEG(runs[0].result.theta_desired), "k--", lw=1, label="desired angle")
    for r, label in zip(runs, labels, strict=True):
        ax.plot(r.result.t, DEG(r.result.theta_measured), lw=1.1, label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("measured angle [deg]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _pressures(ax: plt.Axes, runs: list[Run], labels: list[str]) -> None:
    for r, label in zip(runs, labels, strict=True):
        line = ax.plot(r.result.t, r.result.pressure_measured / 1e3, lw=1.1, label=f"{label}: measured")
        if np.any(np.isfinite(r.result.pressure_desired)):
            ax.plot(
                r.result.t, r.result.pressure_desired / 1e3, ":", color=line[0].get_color(), label=f"{label}: model P_d"
            )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("pressure [kPa gauge]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)


def payload_figure(runs: list[Run], title: str, out: Path, name: str, pressure: bool) -> str:
    rows = 2 if pressure else 1
    fig, axes = plt.subplots(rows, 1, figsize=(8, 3.3 * rows), squeeze=False)
    labels = [f"{r.result.payload_kg[0]:g} kg" for r in runs]
    _angles(axes[0, 0], runs, labels)
    axes[0, 0].set_title(title, fontsize=10)
    if pressure:
        _pressures(axes[1, 0], runs, labels)
    return _save(fig, out, name)


def fig5(s: Study, out: Path) -> str:
    g = s.fig5
    assert g is not None
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    marks = (("nu", "bs", "ν optimum"), ("omega", "m^", "ω optimum"), ("j", "r*", "J optimum"))
    for ax, (metric, label) in zip(axes, (("nu", "ν [rad² s]"), ("omega", "ω"), ("j", "J")), strict=True):
        # log10: each metric spans one to two decades over the grid, and the optima sit in the lowest one
        cs = ax.contourf(g.y, g.x, np.log10(getattr(g, metric)), levels=14, cmap="viridis")
        fig.colorbar(cs, ax=ax, label=f"log10 {label}")
        for m, style, text in marks:
            g1, h = g.best(m)
            ax.plot(h, g1, style, ms=9, mec="w", clip_on=False, label=f"{text} (g1 {g1:g}, h {h:g})")
        ax.plot(0.65, 0.45, "wx", ms=10, mew=2, label="paper's J optimum (g1 0.45, h 0.65)")
        ax.set_xlabel("h [V]")
        ax.set_ylabel("g1 [rad]")
        ax.set_title(f"{label}: fuzzy alone, 23 kg, g2 0.6 ({s.sim_plant})", fontsize=9)
    # one legend for the three panels, below them, so that no marker hides behind it
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=4, fontsize=8, facecolor="0.85")
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    fig.savefig(out / "fig05_fuzzy_sweep.png", dpi=110)
    plt.close(fig)
    return "fig05_fuzzy_sweep.png"


def fig8(s: Study, out: Path) -> str:
    g = s.pid[s.rig_plant]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    rows = [int(np.argmin(np.abs(g.x - v))) for v in (1.4, 2.6)]
    from pamcore.metrics import combined_score

    j = combined_score(g.nu[rows], g.omega[rows])
    for ax, (values, label) in zip(axes, ((g.nu[rows], "ν [rad² s]"), (g.omega[rows], "ω"), (j, "J")), strict=True):
        for k, row in enumerate(rows):
            ax.plot(g.y, values[k], "o-", label=f"k_P {g.x[row]:g}")
        ax.set_xlabel("k_I [V/(rad s)]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax.set_title(f"{label}: PID alone (k_D 0), 23 kg ({s.rig_plant})", fontsize=9)
    return _save(fig, out, "fig08_pid_ki.png")


def fig10_windup(s: Study, out: Path) -> str:
    assert s.windup_bounded is not None
    runs = [s.get(s.rig_plant, "pid", 34.0), s.windup_bounded]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    _angles(ax, runs, [run_caption(r) for r in runs])
    ax.set_title(f"Fig 10 detail: PID alone at 34 kg, integral unbounded and bounded ({s.rig_plant})", fontsize=10)
    return _save(fig, out, "fig10_windup.png")


def fig12(s: Study, out: Path) -> str:
    runs = [s.get(s.rig_plant, "pid", 23.0), s.get(s.rig_plant, "fuzzy", 23.0)]
    fig, ax = plt.subplots(figsize=(8, 3.6))
    _angles(ax, runs, [run_caption(r) for r in runs])
    ax.set_title(f"Fig 12: PID and fuzzy alone at 23 kg ({s.rig_plant})", fontsize=10)
    return _save(fig, out, "fig12_pid_vs_fuzzy.png")


def fig13(s: Study, out: Path) -> str:
    runs = [s.get(s.sim_plant, "ff+fuzzy", 45.0, FIG13_FF_FUZZY), s.get(s.rig_plant, "ff+fuzzy", 45.0, FIG13_FF_FUZZY)]
    fig, axes = plt.subplots(2, 1, figsize=(8, 6.6))
    labels = [r.plant for r in runs]
    _angles(axes[0], runs, labels)
    _pressures(axes[1], runs, labels)
    axes[0].set_title(f"Fig 13: {run_caption(runs[0])}, 45 kg, on both plants", fontsize=10)
    return _save(fig, out, "fig13_sim_vs_rig.png")


def fig14(s: Study, out: Path) -> str:
    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    shown = [k for k, km in enumerate(s.km_values) if abs(km * 4 - round(km * 4)) < 1e-9]  # every 0.25
    for k in shown:
        r = s.km_runs[k]
        axes[0].plot(r.result.t, DEG(r.result.theta_measured), lw=1, label=f"k_M {s.km_values[k]:g}")
    axes[0].plot(s.km_runs[0].result.t, DEG(s.km_runs[0].result.theta_desired), "k--", lw=1, label="desired angle")
    axes[0].set_xlabel("time [s]")
    axes[0].set_ylabel("measured angle [deg]")
    axes[0].legend(fontsize=6, ncol=2)
    rms = [r.metrics.overall.rms_error_deg for r in s.km_runs]
    rest = [abs(r.metrics.phases["final_rest"].steady_state_error_deg) for r in s.km_runs]
    axes[1].plot(s.km_values, rms, "o-", label="RMS error over 25 s")
    axes[1].plot(s.km_values, rest, "s-", label="|error| at the final rest (last 1 s)")
    axes[1].axvline(0.5, color="k", ls=":", label="paper's optimum k_M 0.5")
    axes[1].set_xlabel("k_M [1/s]")
    axes[1].set_ylabel("[deg]")
    axes[1].legend(fontsize=7)
    for k in (0, int(np.argmin(rms)), len(s.km_runs) - 1):
        r = s.km_runs[k]
        line = axes[2].plot(
            r.result.t, r.result.pressure_measured / 1e3, lw=1, label=f"k_M {s.km_values[k]:g}: measured"
        )
        axes[2].plot(r.result.t, r.result.pressure_desired / 1e3, ":", color=line[0].get_color(), label="model P_d")
    axes[2].set_xlabel("time [s]")
    axes[2].set_ylabel("pressure [kPa gauge]")
    axes[2].legend(fontsize=6)
    for ax in axes:
        ax.grid(alpha=0.3)
    gains = gain_text("fuzzy", s.km_runs[0].gains)
    axes[0].set_title(f"Fig 14: ff+fuzzy ({gains}), 23 kg, k_M varied ({s.rig_plant})", fontsize=9)
    return _save(fig, out, "fig14_km_sweep.png")


def fig15(s: Study, out: Path) -> str:
    runs = [s.get(s.rig_plant, c, 11.0) for c in ("pid", "fuzzy", "ff+pid", "ff+fuzzy")]
    fig, ax = plt.subplots(figsize=(8, 3.8))
    _angles(ax, runs, [run_caption(r) for r in runs])
    ax.set_title(f"Fig 15: the four controllers at 11 kg ({s.rig_plant})", fontsize=10)
    return _save(fig, out, "fig15_all_four.png")


def fig16(s: Study, out: Path) -> str:
    d = s.disturbance
    assert d is not None
    fig, ax = plt.subplots(figsize=(8, 3.6))
    _angles(ax, [d.run], [run_caption(d.run)])
    ax2 = ax.twinx()
    ax2.plot(d.run.result.t, d.run.result.payload_kg, "r:", lw=1, label="payload")
    ax2.set_ylabel("payload [kg]", color="r")
    ax2.legend(fontsize=7, loc="lower right")
    ax.set_title(f"Fig 16: 27 kg added over 2 s at hold, removed 10 s later ({s.rig_plant})", fontsize=10)
    return _save(fig, out, "fig16_payload_step.png")


def all_figures(s: Study, out: Path) -> dict[str, tuple[str, str, str]]:
    """name -> (file, plant, caption); captions read the gains from the runs."""
    sim, rig = s.sim_plant, s.rig_plant
    f6 = [s.get(sim, "ff+fuzzy", p, FIG6_FF_FUZZY) for p in SIMULATION_PAYLOADS]
    f7 = [s.get(sim, "ff+pid", p, FIG7_FF_PID) for p in SIMULATION_PAYLOADS]
    f10 = [s.get(rig, "pid", p) for p in EXPERIMENT_PAYLOADS]
    f11 = [s.get(rig, "fuzzy", p) for p in EXPERIMENT_PAYLOADS]
    title6 = f"Fig 6: {run_caption(f6[0])} at three payloads ({sim})"
    title7 = f"Fig 7: {run_caption(f7[0])} at three payloads ({sim})"
    title10 = f"Fig 10: {run_caption(f10[0])} ({rig})"
    title11 = f"Fig 11: {run_caption(f11[0])} ({rig})"
    return {
        "fig05": (fig5(s, out), sim, "Fig 5: ν, ω and J over g1 × h, fuzzy alone at 23 kg, g2 0.6."),
        "fig06": (payload_figure(f6, title6, out, "fig06_ff_fuzzy.png", True), sim, title6),
        "fig07": (payload_figure(f7, title7, out, "fig07_ff_pid.png", True), sim, title7),
        "fig08": (fig8(s, out), rig, "Fig 8: PID alone at 23 kg, k_I varied at k_P 1.4 and 2.6 (k_D 0)."),
        "fig10": (payload_figure(f10, title10, out, "fig10_pid.png", False), rig, title10),
        "fig10_windup": (fig10_windup(s, out), rig, "Fig 10 detail: the integral bounded at 0.3 V, 34 kg."),
        "fig11": (payload_figure(f11, title11, out, "fig11_fuzzy.png", False), rig, title11),
        "fig12": (fig12(s, out), rig, "Fig 12: PID and fuzzy alone at 23 kg."),
        "fig13": (
            fig13(s, out),
            f"{sim} and {rig}",
            f"Fig 13: {run_caption(s.get(sim, 'ff+fuzzy', 45.0, FIG13_FF_FUZZY))}, 45 kg.",
        ),
        "fig14": (
            fig14(s, out),
            rig,
            f"Fig 14: ff+fuzzy ({gain_text('fuzzy', s.km_runs[0].gains)}), 23 kg, k_M varied.",
        ),
        "fig15": (fig15(s, out), rig, "Fig 15: the four controllers at 11 kg, each at its listed gains."),
        "fig16": (
            fig16(s, out),
            rig,
            f"Fig 16: {run_caption(s.disturbance.run) if s.disturbance else ''}, 27 kg in and out.",
        ),
    }
