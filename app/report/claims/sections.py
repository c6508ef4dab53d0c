"""Claims of the paper's text that no one figure carries: §3.1.1's output low-pass, the supply pressure
remark, and the conclusions."""

from __future__ import annotations

from app.report.claims._base import Claim, _claim, _fmt_list, _phase, _pid, grade, register
from app.report.study import EXPERIMENT_PAYLOADS, FIG6_FF_FUZZY, HIGH_SUPPLY_GAUGE_PA, NO_LOW_PASS_HZ, Study


@register
def sec311_low_pass(s: Study) -> Claim:
    on = s.get(s.rig_plant, "pid", 23.0).metrics.overall
    off = s.get(s.rig_plant, "pid", 23.0, {"output_cutoff_hz": NO_LOW_PASS_HZ}).metrics.overall
    smoother = on.omega < off.omega
    slight = on.rms_error_deg >= off.rms_error_deg and on.rms_error_deg <= 1.25 * off.rms_error_deg
    return _claim(
        "sec3_1_1.low_pass",
        "§3.1.1",
        s.rig_plant,
        '§3.1.1: "adding a low-pass filter to the controller output to eliminate high-frequency content and to '
        'provide a smoother response, while only slightly increasing total error"',
        f"PID at 23 kg with its 5-Hz output low-pass against {NO_LOW_PASS_HZ:g} Hz (none, in effect): yes if ω is "
        "lower with the filter and the RMS error higher by at most 25 %; partly if ω is lower",
        f"ω {on.omega:.3f} with, {off.omega:.3f} without; RMS {on.rms_error_deg:.2f}° with, "
        f"{off.rms_error_deg:.2f}° without",
        grade(smoother and slight, smoother),
        "with the filter the loop hunts harder at hold (its phase lag feeds the dead-band limit cycle), so the "
        "response is rougher, not smoother.",
    )


@register
def text_higher_supply(s: Study) -> Claim:
    assert s.high_supply is not None
    base = _phase(s.get(s.sim_plant, "ff+fuzzy", 45.0, FIG6_FF_FUZZY), "lift")
    high = _phase(s.high_supply, "lift")
    return _claim(
        "text.higher_supply",
        "text (Fig 6)",
        s.sim_plant,
        '§4.2: "Error during the lift ramp is seen to increase with increasing payload, because the maximum mass flow '
        "rate of air decreases as upstream pressure and downstream pressure converge. This effect could be reduced "
        'with higher source pressure"',
        f"ff + fuzzy (Fig 6 gains) at 45 kg, plant and model at {HIGH_SUPPLY_GAUGE_PA / 1e6:g} MPa against 0.83 MPa "
        "gauge: yes if the lift-phase RMS error falls by at least 10 %; partly if it falls",
        f"lift RMS {base:.2f}° at 0.83 MPa, {high:.2f}° at {HIGH_SUPPLY_GAUGE_PA / 1e6:g} MPa",
        grade(high <= 0.9 * base, high < base),
        "the heavy lift is not flow-limited in this model at that payload.",
    )


@register
def conclusions_pid_lift(s: Study) -> Claim:
    fz = [_phase(s.get(s.rig_plant, "fuzzy", p), "lift") for p in EXPERIMENT_PAYLOADS]
    pid = [_phase(r, "lift") for r in _pid(s)]
    better = [p < f for p, f in zip(pid, fz, strict=True)]
    return _claim(
        "conclusions.pid_lift",
        "conclusions",
        s.rig_plant,
        '§6: "PID control demonstrated higher accuracy and smoothness than fuzzy control during the lifting phase"',
        "yes if PID's lift-phase RMS error is below fuzzy's at 11, 23 and 34 kg; partly at one or two",
        f"lift RMS PID {_fmt_list(pid, '°')} vs fuzzy {_fmt_list(fz, '°')}",
        grade(all(better), any(better)),
        "the fuzzy lift is as accurate as PID's at that payload in this model.",
    )


@register
def conclusions_robust_to_payload(s: Study) -> Claim:
    spread = {}
    for c in ("pid", "fuzzy"):
        rms = [s.get(s.rig_plant, c, p).metrics.overall.rms_error_deg for p in (11.0, 23.0, 34.0, 45.0)]
        spread[c] = max(rms) / min(rms)
    worst = max(spread.values())
    return _claim(
        "conclusions.robust_to_payload",
        "conclusions",
        s.rig_plant,
        '§6: "output feedback controllers demonstrated robustness to variations in payload weight over a large range '
        'of motion"',
        "RMS error over 25 s at 11-45 kg: yes if for PID and for fuzzy the largest is at most 1.5× the smallest; "
        "partly at most 2×",
        "largest / smallest RMS " + ", ".join(f"{c} {v:.2f}" for c, v in spread.items()),
        grade(worst <= 1.5, worst <= 2.0),
        "the error grows with payload more than the paper's reading allows.",
    )
