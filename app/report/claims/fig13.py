"""Fig 13: ff + fuzzy at 45 kg on both plants."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
    UNTESTABLE,
    Claim,
    _claim,
    grade,
    register,
)
from app.report.study import (
    FIG13_FF_FUZZY,
    Run,
    Study,
)
from pamcore.plant import nominal_model
from pamcore.statics import hold_pressure


def _fig13(s: Study) -> tuple[Run, Run]:
    return s.get(s.sim_plant, "ff+fuzzy", 45.0, FIG13_FF_FUZZY), s.get(s.rig_plant, "ff+fuzzy", 45.0, FIG13_FF_FUZZY)


@register
def fig13_agree_but_rest(s: Study) -> Claim:
    sim, rig = _fig13(s)
    before = sim.result.t < sim.result.trajectory.phase("final_rest").start_s
    diff = float(np.degrees(np.sqrt(np.mean((sim.result.theta_measured - rig.result.theta_measured)[before] ** 2))))
    return _claim(
        "fig13.agree_but_rest",
        "Fig 13",
        f"{s.sim_plant} vs {s.rig_plant}",
        '§5.2.1: "The only major difference between simulation and experimental results is the final resting angle '
        'after the return stage"',
        "not testable in simulation: the two plants differ only in p_lo by construction (docs/model.md §2.3), "
        "so their agreement before the final rest is built in, and the repository holds no plant identified "
        "from the rig to compare with; shown for reference only",
        f"RMS difference before the final rest {diff:.2f}° (not judged)",
        UNTESTABLE,
        "the experiment is the rig's; a simulated stand-in that differs in one parameter cannot disagree with "
        "paper-sim anywhere else.",
    )


@register
def fig13_final_rest_error(s: Study) -> Claim:
    sim, rig = _fig13(s)
    e_sim = abs(sim.metrics.phases["final_rest"].steady_state_error_deg)
    e_rig = abs(rig.metrics.phases["final_rest"].steady_state_error_deg)
    p_model = hold_pressure(nominal_model(), rig.result.trajectory.start_rad, 45.0) / 1e3
    res = rig.result
    last = res.t >= res.trajectory.duration_s - 1.0
    p_plant = float(np.mean(res.pressure_measured[last]) / 1e3)
    return _claim(
        "fig13.final_rest_error",
        "Fig 13",
        f"{s.sim_plant} vs {s.rig_plant}",
        '§5.2.1: "the final resting angle after the return stage, which maintains a steady-state error even after 5 s '
        'in the experiment. The major cause of the discrepancy is that the PAM model is inaccurate at low pressures"',
        "yes if the rig-like |error| over the last second of the final rest is at least 1° and twice "
        "paper-sim's; partly at least 0.5°",
        f"|final-rest error| {s.rig_plant} {e_rig:.2f}°, {s.sim_plant} {e_sim:.2f}°; rest pressure {p_plant:.0f} kPa "
        f"on {s.rig_plant}, {p_model:.0f} kPa in the model",
        grade(e_rig >= 1.0 and e_rig >= 2.0 * e_sim, e_rig >= 0.5),
        f"at 45 kg the model's rest pressure is {p_model:.0f} kPa and {s.rig_plant} holds {p_plant:.0f} kPa at "
        "the final rest, both well under the 275 kPa where the deficit ends, yet the feedback closes the gap "
        "within 5 s; the joint friction and muscle hysteresis the paper also blames are not in the model.",
    )
