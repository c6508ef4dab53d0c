"""Fig 15: feedforward against feedback alone."""

from __future__ import annotations

from app.report.claims._base import (
    Claim,
    _claim,
    _phase,
    grade,
    register,
)
from app.report.study import (
    Study,
)


@register
def fig15_all_stages(s: Study) -> Claim:
    phases = ("lift", "hold", "return", "final_rest")
    pairs = (("ff+pid", "pid"), ("ff+fuzzy", "fuzzy"))
    wins = {
        f"{ff} {ph}": _phase(s.get(s.rig_plant, ff, 11.0), ph) < _phase(s.get(s.rig_plant, fb, 11.0), ph)
        for ff, fb in pairs
        for ph in phases
    }
    lost = [name for name, won in wins.items() if not won]
    n_won = len(wins) - len(lost)
    return _claim(
        "fig15.all_stages",
        "Fig 15",
        s.rig_plant,
        "the feedforward term increases accuracy in all stages of the response (11 kg)",
        "phase RMS of ff+pid vs pid and ff+fuzzy vs fuzzy over lift, hold, return and final rest: yes if "
        "feedforward is better in all 8; partly in 6",
        f"better in {n_won} of 8" + (f" (not: {', '.join(lost)})" if lost else ""),
        grade(n_won == 8, n_won >= 6),
        "at 11 kg the rest and early-lift pressures lie inside rig-like's low-pressure deficit, where the "
        "feedforward's nominal model asks for too little pressure, so in some stages the feedback alone does better.",
    )


@register
def fig15_less_oscillation(s: Study) -> Claim:
    ffpid, pid = (
        s.get(s.rig_plant, "ff+pid", 11.0).metrics.overall.omega,
        s.get(s.rig_plant, "pid", 11.0).metrics.overall.omega,
    )
    return _claim(
        "fig15.less_oscillation",
        "Fig 15",
        s.rig_plant,
        "feedforward with PID control also decreases oscillation in comparison to PID control alone",
        "yes if ω of ff+pid is below ω of PID at 11 kg",
        f"ω ff+pid {ffpid:.3f}, PID {pid:.3f}",
        grade(ffpid < pid),
        "with k_P = 5 ff+PID hunts at hold on rig-like (docs/model.md §2.3), more than PID alone with k_P = 1.4; the "
        "damping b that sets this is an assumption.",
    )


@register
def fig15_ff_beats_feedback(s: Study) -> Claim:
    rows = []
    ok = []
    for p in (11.0, 23.0, 45.0):
        rms = {
            c: s.get(s.rig_plant, c, p).metrics.overall.rms_error_deg for c in ("pid", "fuzzy", "ff+pid", "ff+fuzzy")
        }
        ok.append(max(rms["ff+pid"], rms["ff+fuzzy"]) < min(rms["pid"], rms["fuzzy"]))
        rows.append(f"{p:g} kg: " + ", ".join(f"{c} {v:.2f}°" for c, v in rms.items()))
    return _claim(
        "fig15.ff_beats_feedback",
        "Fig 15",
        s.rig_plant,
        "model-based feedforward with feedback is more accurate than feedback alone, for varying payloads",
        "yes if both feedforward controllers have a lower RMS error than both feedback ones at 11, 23 and "
        "45 kg; partly at two of them",
        "; ".join(rows),
        grade(all(ok), sum(ok) >= 2),
        "at that payload one feedforward controller loses at the rest angles, where the model is poor.",
    )
