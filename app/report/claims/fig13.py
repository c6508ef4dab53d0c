"""Fig 13: ff + fuzzy at 45 kg on both plants."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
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
        "the only major difference between simulation and experiment is the final resting angle (45 kg)",
        "yes if the two plants' angle traces differ by less than 1.5° RMS before the final rest; partly 3°",
        f"RMS difference before the final rest {diff:.2f}°",
        grade(diff < 1.5, diff < 3.0),
        "the larger deficit also slows the start of the lift, which the paper's traces do not show.",
    )


@register
def fig13_final_rest_error(s: Study) -> Claim:
    sim, rig = _fig13(s)
    e_sim = abs(sim.metrics.phases["final_rest"].steady_state_error_deg)
    e_rig = abs(rig.metrics.phases["final_rest"].steady_state_error_deg)
    return _claim(
        "fig13.final_rest_error",
        "Fig 13",
        f"{s.sim_plant} vs {s.rig_plant}",
        "a steady-state error at the final rest even after 5 s in the experiment, from the low-pressure model error",
        "yes if the rig-like |error| over the last second of the final rest is at least 1° and twice "
        "paper-sim's; partly at least 0.5°",
        f"|final-rest error| {s.rig_plant} {e_rig:.2f}°, {s.sim_plant} {e_sim:.2f}°",
        grade(e_rig >= 1.0 and e_rig >= 2.0 * e_sim, e_rig >= 0.5),
        "at 45 kg the rest pressure is close to the 0.275 MPa threshold, where rig-like's deficit is small; the "
        "joint friction and muscle hysteresis the paper also blames are not in the model.",
    )
