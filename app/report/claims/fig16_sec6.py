"""Fig 16 and §6: a payload added at hold, and stability."""

from __future__ import annotations

from app.report.claims._base import (
    Claim,
    _claim,
    grade,
    register,
)
from app.report.study import (
    OPEN_LOOP_PUSH_KG,
    Study,
)


@register
def fig16_deflection(s: Study) -> Claim:
    d = s.disturbance
    assert d is not None
    return _claim(
        "fig16.deflection",
        "Fig 16",
        s.rig_plant,
        '§5.3: "The system deflects by about 10 deg"',
        "27 kg added over 2 s at hold: yes if the largest deflection is 5-15°; partly 3-20°",
        f"{d.deflection_deg:.1f}°",
        grade(5.0 <= d.deflection_deg <= 15.0, 3.0 <= d.deflection_deg <= 20.0),
        "how fast the person gets in (2 s here) is not given and sets the deflection.",
    )


@register
def fig16_recovery(s: Study) -> Claim:
    d = s.disturbance
    assert d is not None
    return _claim(
        "fig16.recovery",
        "Fig 16",
        s.rig_plant,
        '§5.3: "but soon recovers to the desired angle"',
        "yes if the arm is back within 2° within 5 s of the start of loading; partly within 8 s",
        f"{d.recovered_after_s:.2f} s",
        grade(d.recovered_after_s <= 5.0, d.recovered_after_s <= 8.0),
        "the feedforward assumes the empty arm, so only the integral brings it back.",
    )


@register
def sec6_stable(s: Study) -> Claim:
    worst = max(s.open_loop, key=lambda x: x.decay)
    return _claim(
        "sec6.stable",
        "§5-6",
        s.rig_plant,
        '§6: "When the open-loop system is in static equilibrium at any point between the joint limits, the system is '
        'stable because of the large passive damping component inherent to pneumatic muscles"',
        f"valves shut (u = 0) at an equilibrium at 30/60/80° with 0/23/45 kg, pushed by {OPEN_LOOP_PUSH_KG:g} kg "
        "more: yes if in all 9 cases the true angle's peak-to-peak over the last 2 s of 10 s is below 5 % of its "
        "first swing; partly below 20 %",
        f"worst: {worst.last_ptp_deg:.3f}° left of a {worst.first_swing_deg:.2f}° first swing ({worst.decay:.1%}, "
        f"{worst.angle_deg:g}° {worst.payload_kg:g} kg)",
        grade(worst.decay < 0.05, worst.decay < 0.20),
        "the air spring's damping at that load is too light to bring the arm to rest: the damping b is an assumption.",
    )
