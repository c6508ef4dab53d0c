"""Admission by simulation (app/services/admission.py): the runs a black-box pass saw move the arm at two to
three times the 30-deg/s limit are refused, and what is admitted stays within 30 + 5 deg/s."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from app.schemas.api import PreviewIn, RunCreate
from app.schemas.motion import PAYLOAD_MAX_KG, LiftHoldReturnSpec, PlannedSpec, StepsSpec, WaypointsSpec
from app.services.admission import SPEED_MARGIN_DEG_S, Admission, admit, window_speed
from app.services.control import check_holdable
from app.services.errors import Invalid
from app.services.preview import preview_run
from pamcore.controllers import make_controller
from pamcore.plant import plant_preset
from pamcore.sim import simulate

PLANTS = ("paper-sim", "rig-like")
CONTROLLERS = ("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy")
ISSUE_BOUND_DEG_S = 35.0  # the 30-deg/s motion limit + 5 (issue 23)
DT = 1e-3


@pytest.fixture(scope="module", params=PLANTS)
def admission(request: pytest.FixtureRequest) -> Admission:
    return Admission(plant_preset(request.param), request.param, DT)


def _speed_deg_s(theta: np.ndarray) -> float:
    """The supervisor's measure, written out again: the angle's change over 50 ms, at its peak."""
    n = 50
    return math.degrees(float(np.max(np.abs(theta[n:] - theta[:-n])))) / (n * DT)


# what the black-box pass measured (issue 23): the default lift under FF + PID at 34 kg (54-66 deg/s);
# 10 -> 80 deg in 3 s (85-90); rest -> 100 deg at about 30 deg/s (85-90); the return at 10 deg/s (27)
BLACK_BOX = [
    ("default lift, ff+pid, 34 kg", "ff+pid", 34.0, LiftHoldReturnSpec()),
    ("10 -> 80 in 3 s, ff+pid, 34 kg", "ff+pid", 34.0, LiftHoldReturnSpec(lift_s=3.0)),
    ("10 -> 80 in 3 s, ff+pid, 0 kg", "ff+pid", 0.0, LiftHoldReturnSpec(lift_s=3.0)),
    ("rest -> 100 at 30 deg/s, ff+pid, 23 kg", "ff+pid", 23.0, LiftHoldReturnSpec(hold_angle_deg=100.0, lift_s=3.0)),
    (
        "rest -> 100 at 30 deg/s, ff+fuzzy, 23 kg",
        "ff+fuzzy",
        23.0,
        LiftHoldReturnSpec(hold_angle_deg=100.0, lift_s=3.0),
    ),
]


@pytest.mark.parametrize(("what", "controller", "payload_kg", "spec"), BLACK_BOX, ids=[b[0] for b in BLACK_BOX])
def test_the_black_box_runs_are_refused_with_the_prediction(
    admission: Admission, what: str, controller: str, payload_kg: float, spec: LiftHoldReturnSpec
) -> None:
    run = RunCreate(payload_kg=payload_kg, controller=controller, trajectory=spec)  # type: ignore[arg-type]
    with pytest.raises(Invalid) as refused:
        admit(admission, run, None)
    assert refused.value.field == "trajectory"
    assert "predicted peak speed" in refused.value.reason
    assert refused.value.ctx is not None
    prediction = refused.value.ctx["prediction"]
    assert isinstance(prediction, dict)
    assert prediction["peak_speed_deg_s"] > admission.speed_limit_deg_s
    # the prediction is the arm's own speed: an independent run of the same model agrees within 2 deg/s
    alone = simulate(make_controller(controller), spec.to_pamcore(), payload_kg, plant=admission.plant, seed=7)
    assert prediction["peak_speed_deg_s"] == pytest.approx(_speed_deg_s(alone.theta), abs=2.0)
    assert 0.0 < prediction["rms_error_deg"] <= prediction["max_error_deg"]


def test_a_return_at_10_deg_s_runs_within_the_limit(admission: Admission) -> None:
    # the black-box pass read 27 deg/s lowering at 10 deg/s (its sensor noise included, up to about 12 deg/s
    # over the supervisor's 50 ms at rest): the arm itself stays within the bound, and is admitted
    spec = LiftHoldReturnSpec(lift_s=10.0, return_s=7.0)
    for controller in ("ff+pid", "ff+fuzzy"):
        prediction = admission.predict(controller, {}, spec.to_pamcore(), 23.0)
        assert prediction.admitted, prediction.reason
        assert prediction.peak_speed_deg_s <= ISSUE_BOUND_DEG_S


def test_feedforward_alone_at_0_kg_is_refused_for_its_error(admission: Admission) -> None:
    prediction = admission.predict("ff", {}, LiftHoldReturnSpec().to_pamcore(), 0.0)
    assert not prediction.admitted
    assert prediction.reason is not None and "tracking error" in prediction.reason
    assert prediction.max_error_deg > admission.error_limit_deg == pytest.approx(30.0)


def _random_spec(rng: np.random.Generator, payload_kg: float) -> object:
    kind = rng.integers(4)
    rest = float(rng.uniform(0.0, 30.0))
    hold = float(rng.uniform(40.0, 100.0))
    if kind == 0:
        return LiftHoldReturnSpec(
            rest_angle_deg=rest,
            hold_angle_deg=hold,
            rest_s=2.0,
            lift_s=float(rng.uniform(2.5, 12.0)),
            hold_s=3.0,
            return_s=float(rng.uniform(2.5, 12.0)),
            final_rest_s=2.0,
            shape=str(rng.choice(["linear", "smooth"])),  # type: ignore[arg-type]
        )
    if kind == 1:
        ramp = float(rng.uniform(1.0, 4.0))
        return StepsSpec(
            initial_angle_deg=rest,
            steps=[{"time_s": 1.0, "angle_deg": hold}, {"time_s": 9.0, "angle_deg": rest}],  # type: ignore[list-item]
            duration_s=16.0,
            ramp_s=ramp,
        )
    if kind == 2:
        times = np.cumsum(rng.uniform(2.0, 6.0, size=3))
        angles = [rest, hold, float(rng.uniform(rest, hold)), rest]
        points = [{"time_s": 0.0, "angle_deg": rest}] + [
            {"time_s": float(t), "angle_deg": a} for t, a in zip(times, angles[1:], strict=True)
        ]
        return WaypointsSpec(points=points, shape=str(rng.choice(["linear", "smooth"])))  # type: ignore[arg-type]
    return PlannedSpec(
        rest_angle_deg=rest,
        hold_angle_deg=hold,
        payload_kg=payload_kg,
        rest_s=2.0,
        hold_s=3.0,
        final_rest_s=2.0,
        max_rate_deg_s=float(rng.uniform(5.0, 30.0)),
    )


def test_every_admitted_run_of_a_random_sample_keeps_within_30_plus_5_deg_s(admission: Admission) -> None:
    """Random trajectories of every kind x payloads 0-45 kg x the five controllers at their default gains:
    what admission takes, a run of the model with another noise realisation keeps within 35 deg/s."""
    rng = np.random.default_rng(23)
    admitted = refused = 0
    worst = 0.0
    for k in range(40):
        payload = float(rng.uniform(0.0, PAYLOAD_MAX_KG))
        controller = CONTROLLERS[k % len(CONTROLLERS)]
        try:
            spec = _random_spec(rng, payload)
        except ValidationError:
            continue  # beyond the motion limits: the schema refuses it before admission
        trajectory = spec.to_pamcore()  # type: ignore[attr-defined]
        try:
            check_holdable(trajectory.angle_range()[1], payload)
        except Invalid:
            continue
        prediction = admission.predict(controller, {}, trajectory, payload)
        if not prediction.admitted:
            refused += 1
            continue
        admitted += 1
        run = simulate(make_controller(controller), trajectory, payload, plant=admission.plant, seed=k + 1)
        speed = _speed_deg_s(run.theta)
        worst = max(worst, speed)
        assert speed <= ISSUE_BOUND_DEG_S, (controller, payload, spec, prediction)
    assert admitted >= 10 and refused >= 3, (admitted, refused)  # the sample tells both kinds apart
    assert worst > 20.0  # the sample moves the arm: not a pass by standing still


def test_the_window_speed_is_the_supervisors_measure() -> None:
    theta = np.radians(np.arange(0.0, 1.0, DT) * 30.0)  # 30 deg/s exactly
    assert math.degrees(float(np.max(window_speed(theta, DT)))) == pytest.approx(30.0)
    assert len(window_speed(theta[:40], DT)) == 0  # no full window
    assert SPEED_MARGIN_DEG_S + 30.0 < ISSUE_BOUND_DEG_S


def test_a_planned_run_must_be_planned_for_its_payload(admission: Admission) -> None:
    run = RunCreate(payload_kg=34.0, controller="ff+fuzzy", trajectory=PlannedSpec(payload_kg=11.0))
    with pytest.raises(Invalid) as refused:
        admit(admission, run, None)
    assert refused.value.field == "trajectory.payload_kg"


def test_the_preview_finds_the_fastest_admitted_plan(admission: Admission) -> None:
    body = PreviewIn(trajectory=PlannedSpec(payload_kg=23.0), controller="ff+pid", payload_kg=23.0, fastest_rate=True)
    out = preview_run(admission, body)
    assert not out["prediction"]["admitted"]  # the plan at 30 deg/s rings far above the limit
    fastest = out["plan"]["fastest_admitted_rate_deg_s"]
    assert fastest is not None and 5.0 < fastest < 30.0

    def admitted(rate: float) -> bool:
        plan = PlannedSpec(payload_kg=23.0, max_rate_deg_s=rate).to_pamcore()
        return admission.predict("ff+pid", {}, plan, 23.0).admitted

    assert admitted(fastest) and not admitted(fastest + 0.5)


@pytest.mark.timing
def test_an_admission_leaves_the_rest_of_the_web_process_running() -> None:
    """The simulation runs in a request's thread: the event loop (which beats the control loop's heartbeat
    every 20 ms) must not wait for it, so the kernel lets go of the GIL (pamcore/sim.py, nogil)."""
    import threading
    import time

    admission = Admission(plant_preset("paper-sim"), "paper-sim", DT)
    # 600 s at 1 kHz: about 0.3 s of simulation on an idle CI machine (120 s took 0.056 s there, too short
    # for a held GIL to show beside the beats' own scheduling delays)
    steps = [{"time_s": 50.0 * k + 1.0, "angle_deg": 20.0 + 5.0 * k} for k in range(11)]
    spec = StepsSpec(initial_angle_deg=10.0, steps=steps, duration_s=600.0, ramp_s=2.0)  # type: ignore[arg-type]
    trajectory = spec.to_pamcore()
    admission.predict("ff+pid", {}, trajectory, 23.0)  # compiled
    gaps: list[float] = []
    done = threading.Event()

    def beat() -> None:
        last = time.perf_counter()
        while not done.is_set():
            time.sleep(0.002)
            now = time.perf_counter()
            gaps.append(now - last)
            last = now

    beater = threading.Thread(target=beat)
    beater.start()
    started = time.perf_counter()
    admission.predict("ff+pid", {}, trajectory, 23.0)
    took = time.perf_counter() - started
    done.set()
    beater.join()
    assert took > 0.1  # long enough that holding the GIL would show
    assert max(gaps) < 0.5 * took, (max(gaps), took)
