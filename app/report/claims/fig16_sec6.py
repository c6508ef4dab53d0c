"""Fig 16 and §6: a payload added at hold, and stability."""

from __future__ import annotations

from app.report.claims._base import (
    Claim,
    _claim,
    grade,
    register,
)
from app.report.study import (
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
        "the system deflects by about 10 deg when 27 kg is added (ff + PID)",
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
        "but soon recovers to the desired angle",
        "yes if the arm is back within 2° within 5 s of the start of loading; partly within 8 s",
        f"{d.recovered_after_s:.2f} s",
        grade(d.recovered_after_s <= 5.0, d.recovered_after_s <= 8.0),
        "the feedforward assumes the empty arm, so only the integral brings it back.",
    )


@register
def sec6_stable(s: Study) -> Claim:
    growing = [f"{x.controller} {x.payload_kg:g} kg" for x in s.stability if not x.bounded]
    worst = max(s.stability, key=lambda x: x.late_ptp_deg)
    return _claim(
        "sec6.stable",
        "§5-6",
        s.rig_plant,
        "stable because of the large passive damping component inherent to pneumatic muscles",
        "30-s hold, every controller at its listed gains, 0-45 kg: yes if no peak-to-peak over 20-30 s "
        "exceeds 1.25× that over 5-15 s (or 1°)",
        ("all bounded" if not growing else "growing: " + ", ".join(growing))
        + f"; largest late peak-to-peak {worst.late_ptp_deg:.2f}° ({worst.controller} {worst.payload_kg:g} kg)",
        grade(not growing),
        "a gain set grows an oscillation on the rig-like plant: the damping b is an assumption.",
    )
