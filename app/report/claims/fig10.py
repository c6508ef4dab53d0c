"""Fig 10: PID alone at 11/23/34 kg, and the integral bound."""

from __future__ import annotations

import numpy as np

from app.report.claims._base import (
    Claim,
    _claim,
    _fmt_list,
    _phase,
    _pid,
    grade,
    register,
)
from app.report.plants import plant_of
from app.report.study import (
    Study,
    hold_ptp_deg,
)


@register
def fig10_start_delay(s: Study) -> Claim:
    delays = [r.metrics.start_delay_s for r in _pid(s)]
    return _claim(
        "fig10.start_delay",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "the joint initiated positive rotation with about 1 s of delay"',
        "start delay (lift start until θ is 1° up), PID at 11/23/34 kg: yes if all in 0.6-1.4 s; partly in 0.4-1.8 s",
        "start delay " + _fmt_list(delays, " s"),
        grade(all(0.6 <= d <= 1.4 for d in delays), all(0.4 <= d <= 1.8 for d in delays)),
        "the valve's dead band and the pressure needed to lift off the rest are assumptions (docs/model.md §5).",
    )


@register
def fig10_delay_grows(s: Study) -> Claim:
    delays = [r.metrics.start_delay_s for r in _pid(s)]
    return _claim(
        "fig10.delay_grows",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "Additional payload prevented contraction until the pressure increased, which slightly added to the '
        'delay"',
        "yes if the start delay rises strictly 11 < 23 < 34 kg; partly if 34 kg's exceeds 11 kg's",
        "start delay " + _fmt_list(delays, " s"),
        grade(bool(np.all(np.diff(delays) > 0)), delays[-1] > delays[0]),
        "the rest pressure already holds each payload, so the extra pressure to start is small.",
    )


@register
def fig10_error_grows(s: Study) -> Claim:
    nu = [r.metrics.overall.nu for r in _pid(s)]
    return _claim(
        "fig10.error_grows",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "The cumulative angle error over the trajectory also increases with payload"',
        "yes if ν (eq 15) rises strictly 11 < 23 < 34 kg; partly if 34 kg's exceeds 11 kg's",
        "ν " + _fmt_list(nu, " rad² s", 4),
        grade(bool(np.all(np.diff(nu) > 0)), nu[-1] > nu[0]),
        "the PID gains hold the error nearly independent of payload in this model.",
    )


@register
def fig10_return_windup(s: Study) -> Claim:
    r = s.get(s.rig_plant, "pid", 34.0)
    bounded = s.windup_bounded
    assert bounded is not None
    ratio = _phase(r, "return") / _phase(r, "lift")
    helped = _phase(bounded, "return") < _phase(r, "return")
    return _claim(
        "fig10.return_windup",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "the undesirably large error in the return stage (arm lowering). With 34 kg (75 lb), this is '
        'attributable to integrator windup"',
        "yes if at 34 kg the return-phase RMS is at least 1.5× the lift-phase RMS and bounding the integral "
        "(0.3 V) lowers it; partly if one holds",
        f"return/lift RMS {ratio:.2f}; return RMS {_phase(r, 'return'):.2f}° unbounded, "
        f"{_phase(bounded, 'return'):.2f}° bounded",
        grade(ratio >= 1.5 and helped, ratio >= 1.5 or helped),
        "in this model the integral is what opens the vent on the return: bounding it makes the return slower, so "
        "the return error is the valve's small opening for small commands, not an integrator that must unwind.",
    )


@register
def fig10_overshoot_past_rest(s: Study) -> Claim:
    r = s.get(s.rig_plant, "pid", 34.0)
    under = r.metrics.overall.undershoot_deg
    stop_deg = plant_of(s.rig_plant).arm.stop_low_deg
    lowest = float(np.degrees(np.min(r.result.theta)))
    at_stop = lowest <= stop_deg + 0.5
    return _claim(
        "fig10.overshoot_past_rest",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "a considerable overshoot past the rest position when the arm is lowered"',
        f"yes if PID at 34 kg goes more than 2° below the rest angle and stays off the {stop_deg:g}° stop (the "
        "controller, not the stop, sets the size); partly if it goes more than 0.5° below or runs into the stop",
        f"{under:.2f}° below rest; lowest true angle {lowest:.2f}°" + (" (on the stop)" if at_stop else ""),
        grade(under > 2.0 and not at_stop, under > 0.5),
        "the arm falls onto the hard stop, so the overshoot's size is the stop's, not one the paper's rig showed.",
    )


@register
def fig10_hold_converges(s: Study) -> Claim:
    ptp = [hold_ptp_deg(r) for r in _pid(s)]
    return _claim(
        "fig10.hold_converges",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "quickly converged to a steady-state during the hold stage"',
        "peak-to-peak of the measured angle over the last 3 s of the hold, PID at 11/23/34 kg: yes if below 1° at "
        "all three; partly below 3°",
        "peak-to-peak " + _fmt_list(ptp, "°"),
        grade(max(ptp) < 1.0, max(ptp) < 3.0),
        "PID hunts at hold in a limit cycle that the gains set, not the plant's details: with k_I 0 or k_P 5 it "
        "shrinks to 1-3.3° at 11-34 kg, while a smaller valve dead band, more damping or no Coulomb friction leave it "
        "(the table under Fig 10; docs/model.md §7).",
    )


@register
def fig10_bound_cuts(s: Study) -> Claim:
    off = s.get(s.rig_plant, "pid", 34.0).metrics.overall.undershoot_deg
    assert s.windup_bounded is not None
    on = s.windup_bounded.metrics.overall.undershoot_deg
    cut = 1.0 - on / off if off > 0 else 0.0
    return _claim(
        "fig10.bound_cuts",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "This problem could be mitigated by preventing the integral term from increasing over certain bounds"',
        "yes if bounding |k_I ∫e| at 0.3 V cuts the undershoot at 34 kg by at least 60 %; partly by 30 %",
        f"{off:.2f}° → {on:.2f}° ({cut:.0%} less)",
        grade(cut >= 0.6, cut >= 0.3),
        "part of the undershoot comes from the proportional term on the fast return, which no bound removes.",
    )


@register
def fig10_bound_not_complete(s: Study) -> Claim:
    assert s.windup_bounded is not None
    on = s.windup_bounded.metrics.overall.undershoot_deg
    return _claim(
        "fig10.bound_not_complete",
        "Fig 10",
        s.rig_plant,
        '§5.1.3: "an anti-integrator windup will not remove this overshoot phenomenon completely, unless the integral '
        'gain is set to zero"',
        "yes if the bounded PID still goes more than 0.2° below rest at 34 kg",
        f"{on:.2f}° below rest with the bound",
        grade(on > 0.2),
        "with the bound the model's arm stops at the rest angle: the rig's hysteresis and friction are not in it.",
    )
