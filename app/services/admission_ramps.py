"""Admission of the ramps the loop tracks outside a run's trajectory (docs/admission.md): an operator's move
(POST /api/move, tracked by FF + PID at its defaults, app/control/proc/handlers.py) and a run's positioning
ramp (`position_rate_deg_s`, tracked by the run's own controller, gains and payload). Each is simulated
from the arm's newest angle like a run (app/services/admission.py) and refused with 422 and the prediction.

What is simulated: the arm at rest at its angle for REST_S, the linear ramp at the rate asked for, then
SETTLE_S at the target (a move ends when the arm has settled there; a run starts from it). The loop limits
the valve while POSITIONING to the lowering's opening (1.5 V); the simulation does not, so on speed it
errs on the side of refusing.
"""

from __future__ import annotations

import math

from app.schemas.api import RunCreate
from app.services.admission import Admission, Prediction
from app.services.errors import Invalid
from pamcore.gain_schedule import GainSchedule
from pamcore.trajectory import Phase, Segment, Trajectory

REST_S = 0.5
SETTLE_S = 2.0
MOVE_CONTROLLER = "ff+pid"  # what the loop tracks a move with (app/control/proc/handlers.py _move)
START_BAND_DEG = 3.0  # a run nearer its start than this starts without a ramp (app/control/proc/reference.py)


def ramp(from_deg: float, to_deg: float, rate_deg_s: float) -> Trajectory:
    """Rest, the linear ramp, settle: the reference the loop tracks for a move or a positioning ramp."""
    span = abs(to_deg - from_deg) / rate_deg_s
    end = REST_S + span
    segment = Segment(REST_S, end, math.radians(from_deg), math.radians(to_deg), "linear")
    phases = [Phase("rest", 0.0, REST_S), Phase("ramp", REST_S, end), Phase("settle", end, end + SETTLE_S)]
    return Trajectory([segment], phases, end + SETTLE_S)


def _refuse(field: str, what: str, prediction: Prediction) -> None:
    if not prediction.admitted:
        raise Invalid(field, f"{what}: {prediction.reason or 'refused'}", {"prediction": prediction.as_dict()})


def admit_move(
    admission: Admission, from_deg: float, to_deg: float, rate_deg_s: float, payload_kg: float
) -> Prediction:
    """A move's prediction, or Invalid naming rate_deg_s with the prediction in its ctx."""
    prediction = admission.predict(MOVE_CONTROLLER, {}, ramp(from_deg, to_deg, rate_deg_s), payload_kg)
    what = f"the move {from_deg:.1f} -> {to_deg:.1f} deg at {rate_deg_s:g} deg/s"
    _refuse("rate_deg_s", what, prediction)
    return prediction


def admit_positioning(
    admission: Admission, spec: RunCreate, from_deg: float, schedule: GainSchedule | None
) -> Prediction | None:
    """The prediction of the ramp that brings the arm from from_deg to the run's start (None when the run has
    no ramp or needs none), or Invalid naming position_rate_deg_s with the prediction in its ctx."""
    start_deg = math.degrees(spec.trajectory.to_pamcore().start_rad)
    rate = spec.position_rate_deg_s
    if rate is None or not math.isfinite(from_deg) or abs(from_deg - start_deg) <= START_BAND_DEG:
        return None
    path = ramp(from_deg, start_deg, rate)
    prediction = admission.predict(spec.controller, spec.gains, path, spec.payload_kg, schedule)
    what = f"the positioning ramp {from_deg:.1f} -> {start_deg:.1f} deg at {rate:g} deg/s"
    _refuse("position_rate_deg_s", what, prediction)
    return prediction
