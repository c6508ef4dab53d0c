"""Holds at known payloads for the payload estimator's calibration on a rig that is not simulated.

A simulated rig is calibrated on the plant it runs (app/control/proc/adaptive.py); a rig over Modbus names
no plant, and its estimate was the uncalibrated balance: paper-sim's muscles pull 0.95 of the model's with
a low-pressure deficit, so 45 kg read 47.5. Its calibration is holds at known payloads, as
pamcore.payload_estimate.calibrate takes them, in a file PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE names:

    {"holds": [{"angle_deg": 40.0, "rate_deg_s": 0.0, "pressure_kpa": 312.4, "payload_kg": 15.0}, ...]}

each the mean angle, its slope and the mean gauge pressure over the last seconds of a still hold with that
payload on the arm (weights, on a real rig), at several payloads and two angles or more. For the emulator,
`pamlab rig-emulator --write-payload-holds FILE` measures them on its plant (emulator_holds); on a real rig,
`pamlab payload-holds --db URL --runs IDS --out FILE` finds them in its recorded runs (holds_from_runs).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from app.rig import registers as r
from pamcore.plant import PlantParams

if TYPE_CHECKING:
    from pamcore.identify import RecordedRun

Hold = tuple[float, float, float, float]  # angle [rad], its rate [rad/s], gauge pressure [Pa], payload [kg]
# what the control process calibrates a simulated rig on too (app/control/proc/adaptive.py)
PAYLOADS_KG = (0.0, 15.0, 30.0, 45.0)
ANGLES_DEG = (40.0, 80.0)
_FIELDS = ("angle_deg", "rate_deg_s", "pressure_kpa", "payload_kg")


class HoldsError(ValueError):
    """A holds file that cannot calibrate the estimator; the message says why."""


def emulator_holds(
    plant: PlantParams, rate_hz: float, register_map: r.RegisterMap | None = None, seed: int = 0
) -> list[Hold]:
    """Holds at PAYLOADS_KG and ANGLES_DEG on the emulated rig's plant under ff+pid at the control rate,
    as its registers carry the readings (angle and pressure in their counts)."""
    from pamcore.payload_estimate import calibration_holds

    m = register_map or r.RegisterMap()
    holds = calibration_holds(plant, PAYLOADS_KG, ANGLES_DEG, dt=1.0 / rate_hz, seed=seed)
    return [
        (
            round(theta / m.angle_rad_per_count) * m.angle_rad_per_count,
            rate,
            round(pressure / m.pressure_pa_per_count) * m.pressure_pa_per_count,
            payload,
        )
        for theta, rate, pressure, payload in holds
    ]


def write_holds(path: Path, holds: Sequence[Hold]) -> None:
    rows = [
        {"angle_deg": math.degrees(a), "rate_deg_s": math.degrees(w), "pressure_kpa": p / 1e3, "payload_kg": m}
        for a, w, p, m in holds
    ]
    path.write_text(json.dumps({"holds": rows}, indent=1) + "\n")


def load_holds(path: Path) -> tuple[Hold, ...]:
    """The holds of a file, in SI; HoldsError naming the file and what is wrong with it."""
    try:
        document = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise HoldsError(f"{path}: {exc}") from None
    rows = document.get("holds") if isinstance(document, dict) else None
    if not isinstance(rows, list) or len(rows) < 3:
        raise HoldsError(f"{path}: needs an object with 'holds', a list of three holds or more")
    out = []
    for i, row in enumerate(rows):
        if not isinstance(row, dict) or set(row) != set(_FIELDS):
            raise HoldsError(f"{path}: hold {i} needs exactly {', '.join(_FIELDS)}")
        values = [row[name] for name in _FIELDS]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values):
            raise HoldsError(f"{path}: hold {i}: every value must be a finite number")
        angle, rate, pressure, payload = values
        if not (0.0 < angle < 180.0 and 0.0 <= payload <= 1000.0 and pressure >= -100.0):
            raise HoldsError(f"{path}: hold {i}: angle 0-180 deg, payload 0-1000 kg, gauge pressure over -100 kPa")
        out.append((math.radians(angle), math.radians(rate), pressure * 1e3, float(payload)))
    return tuple(out)


def holds_from_runs(runs: Mapping[int, RecordedRun]) -> tuple[list[Hold], dict[int, int]]:
    """The still holds of recorded runs (pamcore/still_holds.py) that the estimator can use, with the
    payload each run recorded (on a rig without a load cell, the one the operator typed: pick runs with
    known weights on the arm), and how many each run gave. HoldsError if they cannot calibrate it."""
    from pamcore.payload_estimate import EstimatorParams, calibrate
    from pamcore.plant import nominal_model
    from pamcore.still_holds import still_holds

    min_sin = EstimatorParams().min_sin  # below it the balance does not tell payload from friction
    holds: list[Hold] = []
    found: dict[int, int] = {}
    for run_id, run in runs.items():
        usable = [h for h in still_holds(run.t, run.theta, run.pressure, run.payload_kg) if math.sin(h[0]) >= min_sin]
        found[run_id] = len(usable)
        holds.extend(usable)
    if len(holds) < 3:
        counts = ", ".join(f"run {k}: {n}" for k, n in found.items())
        raise HoldsError(
            f"the runs hold still {len(holds)} times above {math.degrees(math.asin(min_sin)):.1f} deg ({counts}); "
            "calibration needs three holds or more, at several payloads and two angles"
        )
    try:
        calibrate(nominal_model(), holds)
    except ValueError as exc:  # ParameterError: e.g. one payload only, so no force scale fits
        raise HoldsError(f"the runs' holds cannot calibrate the estimate: {exc}") from None
    return holds, found
