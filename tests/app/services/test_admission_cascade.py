"""The cascade under admission (issue 23): the default-style 5-s lifts it used to be refused on (its arm at
up to 37 deg/s where the ramp's rate steps) are admitted at 0-45 kg on paper-sim, rig-like and hysteretic,
and every trajectory admission takes for it runs within the 30-deg/s limit + 5 with another noise
realisation, over a fixed set and a random sample; faster lifts are refused."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from app.schemas.motion import PAYLOAD_MAX_KG, LiftHoldReturnSpec
from app.services.admission import Admission
from app.services.control import check_holdable
from app.services.errors import Invalid
from pamcore.controllers import make_controller
from pamcore.plant import plant_preset
from pamcore.sim import simulate
from tests.app.services.test_admission import _random_spec

PLANTS = ("paper-sim", "rig-like", "hysteretic")
PAYLOADS = (0.0, 11.0, 23.0, 34.0, 45.0)
ISSUE_BOUND_DEG_S = 35.0
DT = 1e-3
FIVE_SECOND_LIFTS = {
    "paper's 10-80-10": LiftHoldReturnSpec(),
    "0-90-0": LiftHoldReturnSpec(rest_angle_deg=0.0, hold_angle_deg=90.0, rest_s=2.0, final_rest_s=2.0),
    "20-60-20": LiftHoldReturnSpec(rest_angle_deg=20.0, hold_angle_deg=60.0, rest_s=2.0, final_rest_s=2.0),
}


@pytest.fixture(scope="module", params=PLANTS)
def admission(request: pytest.FixtureRequest) -> Admission:
    return Admission(plant_preset(request.param), request.param, DT)


def _speed_deg_s(theta: np.ndarray) -> float:
    n = 50
    return math.degrees(float(np.max(np.abs(theta[n:] - theta[:-n])))) / (n * DT)


@pytest.mark.parametrize("name", FIVE_SECOND_LIFTS)
def test_the_five_second_lifts_are_admitted_and_run_within_the_limit(admission: Admission, name: str) -> None:
    # predicted, paper-sim, the paper's lift: 24 / 21 / 21 / 22 / 23 deg/s at 0-45 kg (37 / 30 / 31 / 31 / 30 before
    # the reference's shaping and the model's onset: 0 kg refused); 0 -> 90 deg: 28-30 (28-42 before)
    trajectory = FIVE_SECOND_LIFTS[name].to_pamcore()
    for payload in PAYLOADS:
        try:
            check_holdable(trajectory.angle_range()[1], payload)
        except Invalid:
            continue  # beyond what the supply holds: refused before admission
        prediction = admission.predict("cascade", {}, trajectory, payload)
        assert prediction.admitted, prediction.reason
        run = simulate(make_controller("cascade"), trajectory, payload, plant=admission.plant, seed=11)
        assert _speed_deg_s(run.theta) <= ISSUE_BOUND_DEG_S


def test_a_lift_in_3_s_is_refused(admission: Admission) -> None:
    # 23 deg/s: the arm reaches 36-49 deg/s, so admission is what keeps it within the limit
    trajectory = LiftHoldReturnSpec(lift_s=3.0, return_s=3.0).to_pamcore()
    for payload in (0.0, 23.0, 45.0):
        assert not admission.predict("cascade", {}, trajectory, payload).admitted


def test_every_admitted_cascade_run_of_a_random_sample_keeps_within_30_plus_5_deg_s(admission: Admission) -> None:
    rng = np.random.default_rng(2323)
    admitted = refused = 0
    worst = 0.0
    for k in range(24):
        payload = float(rng.uniform(0.0, PAYLOAD_MAX_KG))
        try:
            spec = _random_spec(rng, payload)
            trajectory = spec.to_pamcore()  # type: ignore[attr-defined]
            check_holdable(trajectory.angle_range()[1], payload)
        except (ValidationError, Invalid):
            continue
        prediction = admission.predict("cascade", {}, trajectory, payload)
        if not prediction.admitted:
            refused += 1
            continue
        admitted += 1
        run = simulate(make_controller("cascade"), trajectory, payload, plant=admission.plant, seed=k + 1)
        speed = _speed_deg_s(run.theta)
        worst = max(worst, speed)
        assert speed <= ISSUE_BOUND_DEG_S, (payload, spec, prediction)
    assert admitted >= 8 and refused >= 2, (admitted, refused)
    assert worst > 20.0
