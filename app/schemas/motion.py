"""Trajectory and payload specs as the operator writes them (degrees, kg, s), validated at the boundary."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, model_validator

from pamcore import trajectory as tr
from pamcore.motion import MotionLimitError, MotionLimits, check_motion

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


TrajectorySpec = Annotated[LiftHoldReturnSpec | StepsSpec | WaypointsSpec, Field(discriminator="kind")]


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
