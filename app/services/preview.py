"""The editor's preview of a trajectory: its reference sampled for the plot, a planned trajectory's moves,
and, given a controller and a payload, the admission's prediction of the run (app/services/admission.py)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from app.schemas.api import PreviewIn
from app.schemas.motion import PlannedSpec, TrajectorySpec
from app.services.admission import Admission
from app.services.control import check_gains
from app.services.errors import Invalid
from pamcore.controllers.gains import GainChanges
from pamcore.motion import peak_rates, sampled_peak_rate

RATE_FLOOR_DEG_S = 2.0  # slower than this a planned lift is not worth proposing
RATE_STEP_DEG_S = 0.5


def preview(spec: TrajectorySpec, rate_hz: float) -> dict[str, Any]:
    """The reference a trajectory spec makes, sampled for the editor's plot."""
    trajectory = spec.to_pamcore()
    t = np.arange(0.0, trajectory.duration_s + 1e-9, 1.0 / rate_hz)
    pos, vel, _ = trajectory.sample(t)
    return {
        "t_s": t.tolist(),
        "angle_deg": np.degrees(pos).tolist(),
        "rate_deg_s": np.degrees(vel).tolist(),
        "phases": [{"name": p.name, "start_s": p.start_s, "end_s": p.end_s} for p in trajectory.phases],
        "duration_s": trajectory.duration_s,
        "peak_rate_deg_s": math.degrees(max(peak_rates(trajectory)[0], sampled_peak_rate(trajectory, 1.0 / rate_hz))),
    }


def plan_summary(spec: PlannedSpec) -> dict[str, Any]:
    plan = spec.plan()
    _, peak_accel = peak_rates(plan.trajectory)
    return {
        "lift_s": plan.lift_s,
        "return_s": plan.return_s,
        "lift_rate_deg_s": math.degrees(plan.lift_rate_rad_s),
        "return_rate_deg_s": math.degrees(plan.return_rate_rad_s),
        "valve_lift_rate_deg_s": math.degrees(plan.valve_lift_rad_s),
        "valve_return_rate_deg_s": math.degrees(plan.valve_return_rad_s),
        "binding_lift": plan.binding_lift,
        "binding_return": plan.binding_return,
        "peak_accel_deg_s2": math.degrees(peak_accel),
        "jerk_deg_s3": spec.max_jerk_deg_s3,
    }


def preview_run(admission: Admission | None, body: PreviewIn) -> dict[str, Any]:
    """preview(), with the plan of a planned trajectory and the prediction of the run when a controller is
    named (the payload: the body's, else a planned trajectory's own)."""
    out = preview(body.trajectory, body.rate_hz)
    if isinstance(body.trajectory, PlannedSpec):
        out["plan"] = plan_summary(body.trajectory)
    if body.controller is None or admission is None:
        return out
    check_gains(body.controller, body.gains)
    payload = body.payload_kg
    if payload is None and isinstance(body.trajectory, PlannedSpec):
        payload = body.trajectory.payload_kg
    if payload is None:
        raise Invalid("payload_kg", "a prediction of the run needs its payload")
    prediction = admission.predict(body.controller, body.gains, body.trajectory.to_pamcore(), payload)
    out["prediction"] = prediction.as_dict()
    if isinstance(body.trajectory, PlannedSpec) and body.fastest_rate:  # about eight simulations: on request
        out["plan"]["fastest_admitted_rate_deg_s"] = fastest_admitted_rate(
            admission, body.trajectory, body.controller, body.gains, payload
        )
    return out


def fastest_admitted_rate(
    admission: Admission, spec: PlannedSpec, controller: str, gains: GainChanges, payload_kg: float
) -> float | None:
    """The highest max_rate_deg_s (to RATE_STEP_DEG_S, up to the spec's own) at which the plan is admitted
    for this controller, gains and payload; None when not even RATE_FLOOR_DEG_S is. Bisection: the
    predicted peak speed rises with the planned rate, but not strictly, so the answer is one admitted rate
    with a refused one within a step above it, not the proof that none above is admitted."""

    def admitted(rate: float) -> bool:
        plan = spec.model_copy(update={"max_rate_deg_s": rate}).to_pamcore()
        return admission.predict(controller, gains, plan, payload_kg).admitted

    low, high = RATE_FLOOR_DEG_S, spec.max_rate_deg_s
    if admitted(high):
        return high
    if not admitted(low):
        return None
    while high - low > RATE_STEP_DEG_S:
        middle = round((low + high) / 2.0 / RATE_STEP_DEG_S) * RATE_STEP_DEG_S
        if middle in (low, high):
            break
        low, high = (middle, high) if admitted(middle) else (low, middle)
    return low
