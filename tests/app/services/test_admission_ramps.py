"""Admission of a move and of a run's positioning ramp (app/services/admission_ramps.py): simulated from the
arm's angle like a run, refused with the prediction, admitted when slow enough."""

from __future__ import annotations

import math

import pytest

from app.schemas.api import RunCreate
from app.schemas.motion import LiftHoldReturnSpec
from app.services.admission import Admission
from app.services.admission_ramps import REST_S, SETTLE_S, admit_move, admit_positioning, ramp
from app.services.errors import Invalid
from pamcore.plant import plant_preset

DT = 1e-3
# the model's say (paper-sim): FF + PID from 10 to 60 deg at 10 deg/s at 23 kg rings up to 33.8 deg/s
MOVE_REFUSED = (10.0, 60.0, 10.0, 23.0)
POSITIONING_FROM_DEG = 10.0
POSITIONING_REFUSED = {
    "payload_kg": 23.0,
    "controller": "ff+pid",
    # the run itself, 60 -> 70 deg at 1 deg/s, is admitted; its ramp from 10 deg at 10 deg/s is not
    "trajectory": LiftHoldReturnSpec(
        rest_angle_deg=60.0, hold_angle_deg=70.0, rest_s=2.0, lift_s=10.0, hold_s=2.0, return_s=10.0, final_rest_s=2.0
    ),
    "position_rate_deg_s": 10.0,
}


@pytest.fixture(scope="module")
def admission() -> Admission:
    return Admission(plant_preset("paper-sim"), "paper-sim", DT)


def test_the_ramp_rests_moves_at_the_rate_and_settles():
    path = ramp(10.0, 60.0, 5.0)
    assert path.duration_s == pytest.approx(REST_S + 10.0 + SETTLE_S)
    assert math.degrees(path.peak_rate()) == pytest.approx(5.0)
    assert math.degrees(path.start_rad) == pytest.approx(10.0)
    assert [p.name for p in path.phases] == ["rest", "ramp", "settle"]


def test_a_slow_move_is_admitted(admission: Admission):
    prediction = admit_move(admission, 10.0, 60.0, 5.0, 23.0)
    assert prediction.admitted and prediction.controller == "ff+pid"
    assert prediction.peak_speed_deg_s < admission.speed_limit_deg_s


def test_a_move_the_model_says_overshoots_is_refused_with_the_prediction(admission: Admission):
    with pytest.raises(Invalid) as refused:
        admit_move(admission, *MOVE_REFUSED)
    assert refused.value.field == "rate_deg_s"
    assert "the move" in refused.value.reason and "predicted" in refused.value.reason
    assert refused.value.ctx is not None
    prediction = refused.value.ctx["prediction"]
    assert isinstance(prediction, dict) and not prediction["admitted"]
    assert prediction["peak_speed_deg_s"] > prediction["speed_limit_deg_s"] or (
        prediction["max_error_deg"] > prediction["error_limit_deg"]
    )


def test_a_positioning_ramp_is_admitted_as_its_run_is(admission: Admission):
    spec = RunCreate(payload_kg=23.0, controller="cascade", trajectory=LiftHoldReturnSpec(), position_rate_deg_s=5.0)
    prediction = admit_positioning(admission, spec, 40.0, None)
    assert prediction is not None and prediction.admitted and prediction.controller == "cascade"
    # near its start (within the loop's 3-deg band) a run needs no ramp, and one without a rate gets none
    assert admit_positioning(admission, spec, 11.0, None) is None
    assert admit_positioning(admission, spec.model_copy(update={"position_rate_deg_s": None}), 40.0, None) is None


def test_a_positioning_ramp_the_model_refuses_names_its_rate(admission: Admission):
    spec = RunCreate(**POSITIONING_REFUSED)  # type: ignore[arg-type]
    assert admission.predict(spec.controller, {}, spec.trajectory.to_pamcore(), spec.payload_kg).admitted
    with pytest.raises(Invalid) as refused:
        admit_positioning(admission, spec, POSITIONING_FROM_DEG, None)
    assert refused.value.field == "position_rate_deg_s"
    assert "positioning ramp" in refused.value.reason
    assert refused.value.ctx is not None and not refused.value.ctx["prediction"]["admitted"]  # type: ignore[index]
