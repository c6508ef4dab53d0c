"""Trajectory and payload specs as the operator writes them (degrees, kg, s), validated at the boundary."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, model_validator

from pamcore import planning
from pamcore import trajectory as tr
from pamcore.motion import MotionLimitError, MotionLimits, check_motion
from pamcore.params import ParameterError
from pamcore.plant import nominal_model

JOINT_MIN_DEG = 0.0
JOINT_MAX_DEG = 100.0
PAYLOAD_MAX_KG = 45.0  # the rig's rating, as the README states
RIG_LIMITS = MotionLimits()
MAX_RATE_DEG_S = math.degrees(RIG_LIMITS.max_rate_rad_s)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Angle = Annotated[float, Field(ge=JOINT_MIN_DEG, le=JOINT_MAX_DEG, allow_inf_nan=False)]
# below the floor a duration is a step in disguise (1e-300 s vanishes when added to a time)
Duration = Annotated[float, Field(ge=RIG_LIMITS.min_segment_s, le=600.0, allow_inf_nan=False)]
Payload = Annotated[float, Field(ge=0.0, le=PAYLOAD_MAX_KG, allow_inf_nan=False)]


def _kind_required(schema: dict[str, Any]) -> None:
    # the discriminator needs "kind" although each spec has it as a default: say so in the OpenAPI
    if "kind" in schema.get("properties", {}):
        schema["required"] = sorted({*schema.get("required", []), "kind"})


class _Spec(BaseModel):
    # strict: a JSON boolean or string is not taken for a number
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, json_schema_extra=_kind_required)


def _check_rate(trajectory: tr.Trajectory) -> tr.Trajectory:
    try:
        check_motion(trajectory, RIG_LIMITS)
    except MotionLimitError as exc:
        raise ValueError(str(exc)) from None
    return trajectory


class LiftHoldReturnSpec(_Spec):
    kind: Literal["lift-hold-return"] = "lift-hold-return"
    rest_angle_deg: Angle = 10.0
    hold_angle_deg: Angle = 80.0
    rest_s: Duration = 5.0
    lift_s: Duration = 5.0
    hold_s: Duration = 5.0
    return_s: Duration = 5.0
    final_rest_s: Duration = 5.0
    shape: Literal["linear", "smooth"] = "linear"

    @model_validator(mode="after")
    def _feasible(self) -> LiftHoldReturnSpec:
        _check_rate(self.to_pamcore())
        return self

    def to_pamcore(self) -> tr.Trajectory:
        return tr.lift_hold_return(
            rest_deg=self.rest_angle_deg,
            hold_deg=self.hold_angle_deg,
            rest_s=self.rest_s,
            lift_s=self.lift_s,
            hold_s=self.hold_s,
            return_s=self.return_s,
            final_rest_s=self.final_rest_s,
            shape=self.shape,
        )


class StepPoint(_Spec):
    time_s: Annotated[float, Field(ge=0.0, le=600.0, allow_inf_nan=False)]
    angle_deg: Angle


class StepsSpec(_Spec):
    kind: Literal["steps"] = "steps"
    initial_angle_deg: Angle = 10.0
    steps: list[StepPoint] = Field(min_length=1, max_length=100)
    duration_s: Duration
    ramp_s: Duration = Field(1.0, description="each step is a linear ramp of this duration, within the rate limit")

    @model_validator(mode="after")
    def _feasible(self) -> StepsSpec:
        _check_rate(self.to_pamcore())
        return self

    def to_pamcore(self) -> tr.Trajectory:
        return tr.steps(
            initial_deg=self.initial_angle_deg,
            steps_deg=[(s.time_s, s.angle_deg) for s in self.steps],
            duration_s=self.duration_s,
            ramp_s=self.ramp_s,
        )


class WaypointsSpec(_Spec):
    kind: Literal["waypoints"] = "waypoints"
    points: list[StepPoint] = Field(min_length=2, max_length=200)
    shape: Literal["linear", "smooth"] = "smooth"
    hold_after_s: Annotated[float, Field(ge=0.0, le=600.0, allow_inf_nan=False)] = 2.0

    @model_validator(mode="after")
    def _feasible(self) -> WaypointsSpec:
        _check_rate(self.to_pamcore())
        return self

    def to_pamcore(self) -> tr.Trajectory:
        return tr.waypoints(
            points=[(p.time_s, p.angle_deg) for p in self.points],
            shape=self.shape,
            hold_after_s=self.hold_after_s,
        )


MAX_ACCEL_DEG_S2 = round(math.degrees(RIG_LIMITS.max_accel_rad_s2), 9)  # 60, not 59.99999999999999
PLANNED_MAX_RATE_DEG_S = round(MAX_RATE_DEG_S, 9)
# Floors that keep a plan a motion, not hours of creep: 0.5 deg/s crosses the joint's 100 deg in 200 s, so
# the longest plan lasts about 2200 s with its three 600-s rests; a plan is sampled whole to check it, and
# a rate of 1e-6 deg/s asked for a 254-GiB array
PLANNED_MIN_RATE_DEG_S = 0.5
PLANNED_MIN_LIMIT = 1.0  # deg/s^2 and deg/s^3


class PlannedSpec(_Spec):
    """Rest -> hold -> rest for a payload, each move the shortest within the rate, acceleration and jerk
    limits and the rate the valve and supply deliver at that payload (pamcore/planning.py)."""

    kind: Literal["planned"] = "planned"
    rest_angle_deg: Angle = 10.0
    hold_angle_deg: Angle = 80.0
    payload_kg: Payload = Field(description="the payload the moves are planned for: the run's payload_kg")
    rest_s: Duration = 5.0
    hold_s: Duration = 5.0
    final_rest_s: Duration = 5.0
    max_rate_deg_s: Annotated[
        float, Field(ge=PLANNED_MIN_RATE_DEG_S, le=PLANNED_MAX_RATE_DEG_S, allow_inf_nan=False)
    ] = Field(
        PLANNED_MAX_RATE_DEG_S, description="at most this rate (the rig's limit by default); lower for a gentler motion"
    )
    max_accel_deg_s2: Annotated[float, Field(ge=PLANNED_MIN_LIMIT, le=MAX_ACCEL_DEG_S2, allow_inf_nan=False)] = (
        MAX_ACCEL_DEG_S2
    )
    max_jerk_deg_s3: Annotated[
        float, Field(ge=PLANNED_MIN_LIMIT, le=planning.JERK_LIMIT_DEG_S3, allow_inf_nan=False)
    ] = planning.JERK_LIMIT_DEG_S3

    @model_validator(mode="after")
    def _feasible(self) -> PlannedSpec:
        try:
            _check_rate(self.to_pamcore())
        except ParameterError as exc:
            raise ValueError(f"{exc.field}: {exc.reason}") from None
        return self

    def plan(self) -> planning.Plan:
        # the controllers' model, not the simulated rig's: a stored plan rebuilds the same reference
        return planning.plan_lift_hold_return(
            nominal_model(),
            rest_rad=math.radians(self.rest_angle_deg),
            hold_rad=math.radians(self.hold_angle_deg),
            payload_kg=self.payload_kg,
            rate_rad_s=math.radians(self.max_rate_deg_s),
            accel_rad_s2=math.radians(self.max_accel_deg_s2),
            jerk_rad_s3=math.radians(self.max_jerk_deg_s3),
            rest_s=self.rest_s,
            hold_s=self.hold_s,
            final_rest_s=self.final_rest_s,
        )

    def to_pamcore(self) -> tr.Trajectory:
        return self.plan().trajectory


TrajectorySpec = Annotated[LiftHoldReturnSpec | StepsSpec | WaypointsSpec | PlannedSpec, Field(discriminator="kind")]


class PayloadChangeSpec(_Spec):
    time_s: Annotated[float, Field(ge=0.0, le=3600.0, allow_inf_nan=False)]
    payload_kg: Payload
    ramp_s: Annotated[float, Field(ge=0.0, le=60.0, allow_inf_nan=False)] = 2.0


def payload_schedule(initial_kg: float, changes: list[PayloadChangeSpec]) -> tr.PayloadSchedule:
    return tr.PayloadSchedule(initial_kg, tuple(tr.PayloadChange(c.time_s, c.payload_kg, c.ramp_s) for c in changes))


_TRAJECTORY = TypeAdapter(TrajectorySpec)


def trajectory_from_record(record: dict[str, Any]) -> tr.Trajectory:
    """A stored trajectory spec (its model_dump) back to the pamcore trajectory."""
    return _TRAJECTORY.validate_python(record).to_pamcore()
