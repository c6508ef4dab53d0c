"""Request and response bodies of the REST API: runs, their events and telemetry, status, presets, motion
and previews. Shared parts: app/schemas/common.py; controllers and gains: app/schemas/gains.py; users
and sign-in: app/schemas/users.py."""

from __future__ import annotations

from datetime import datetime
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import (
    Field,
)

from app.schemas.common import MAX_ID, Out, _In
from app.schemas.gains import ControllerName, GainValues, _one_per_controller
from app.schemas.motion import Angle, Finite, LiftHoldReturnSpec, Payload, PayloadChangeSpec, TrajectorySpec

RunStatus = Literal["pending", "running", "completed", "stopped", "aborted", "failed"]


class View3dOut(Out):
    path: str  # where the 3D view is served, now that the cookie for it is set


class AckOut(Out):
    seq: int
    tick: int
    applied: dict[str, Any]


class ScheduleRef(_In):
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[\w .+-]+$")]
    version: Annotated[int, Field(ge=1, le=MAX_ID)] | None = Field(None, description="default: the latest")


class RunCreate(_In):
    trajectory: TrajectorySpec = Field(default_factory=LiftHoldReturnSpec)
    payload_kg: Payload
    controller: ControllerName
    gains: GainValues = Field(default_factory=dict)
    presence_session: Annotated[str, Field(pattern=r"^[0-9a-f]{32}$")] | None = Field(
        None,
        description="operator presence: the session id a WebSocket's hello gave; with that connection gone for "
        "longer than the presence timeout the arm holds. Omitted: the run declares it needs no presence watch.",
    )
    feed_payload_estimate: bool = Field(
        False, description="the feedforward (and a schedule) use the online payload estimate, not payload_kg"
    )
    schedule: ScheduleRef | None = Field(None, description="gains scheduled on the payload, tick by tick")
    position_rate_deg_s: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] | None = Field(
        None,
        description="the arm more than 3 deg from the trajectory's start: bring it there first on a ramp at this rate "
        "(state POSITIONING; the run's record begins at the start), then start. Omitted: such a start is refused (409)",
    )


if TYPE_CHECKING:  # each member is one
    RunCreateIn = RunCreate
else:
    RunCreateIn = _one_per_controller(RunCreate, required=False)


class EventOut(Out):
    id: int
    at: datetime
    tick: int | None
    kind: str
    actor: str
    data: dict[str, Any]
    t_s: float | None = None  # seconds from the start of the run


class RunOut(Out):
    id: int
    status: str
    status_reason: str | None
    operator: str
    controller: str
    gains: dict[str, Any]
    trajectory: dict[str, Any]
    payload_kg: float
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    start_tick: int | None
    end_tick: int | None
    sample_count: int
    metrics: dict[str, Any] | None
    feed_payload_estimate: bool = Field(False, description="the model was fed the online payload estimate")
    schedule: dict[str, Any] | None = Field(None, description="the stored gain schedule it ran on: name, version")
    source_run_id: int | None = Field(None, description="a replay (simulated): the recorded run it was made from")
    twin_residual_deg: float | None = Field(
        None, description="angle RMS of the twin's open-loop replay of this run [deg]; null until computed"
    )
    twin_model: dict[str, Any] | None = Field(None, description="the model that residual is of: name, version")
    events: list[EventOut] | None = None


class RunList(Out):
    items: list[RunOut]
    total: int
    limit: int
    offset: int


class LowerIn(_In):
    target_angle_deg: Angle | None = None
    # from 0.1 deg/s: a slower lowering never ends (and 5e-324 deg/s is 0 rad/s)
    rate_deg_s: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 5.0


class MoveIn(_In):
    angle_deg: Angle
    rate_deg_s: Annotated[float, Field(ge=0.1, le=10.0, allow_inf_nan=False)] = 5.0


class SimPayloadIn(_In):
    payload_kg: Payload
    ramp_s: Annotated[float, Field(ge=0.0, le=60.0, allow_inf_nan=False)] = 2.0


class PresetIn(_In):
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[\w .+-]+$")]
    controller: ControllerName
    gains: GainValues


if TYPE_CHECKING:  # each member is one
    PresetInOne = PresetIn
else:
    PresetInOne = _one_per_controller(PresetIn, required=True)


class PresetOut(Out):
    id: int
    name: str
    controller: str
    gains: dict[str, Any]
    created_by: str
    created_at: datetime


class TelemetryOut(Out):
    run_id: int
    every: int
    columns: dict[str, list[float | None]]


class StatusOut(Out):
    state: str
    reason: str
    controller: str
    gains: dict[str, Any]
    seq: int
    loop_health: dict[str, Any]
    driver: dict[str, Any]
    control_alive: bool
    control_pid: int | None = None
    current_run: int | None
    angle_deg: float | None
    pressure_kpa: float | None
    payload_kg: float | None
    telemetry_ring: str
    viser_port: int


class PreviewIn(_In):
    trajectory: TrajectorySpec
    rate_hz: Annotated[float, Field(ge=1.0, le=100, allow_inf_nan=False)] = 20.0  # samples per second
    # with a controller: the admission's prediction of the run (app/services/admission.py, docs/admission.md)
    controller: ControllerName | None = Field(None, description="predict the run with this controller")
    gains: GainValues = Field(default_factory=dict, description="the run's gains (the controller's defaults else)")
    payload_kg: Payload | None = Field(None, description="the run's payload (a planned trajectory's own by default)")
    fastest_rate: bool = Field(
        False, description="a planned trajectory with a controller: also search the fastest admitted max_rate_deg_s"
    )


class PreviewOut(Out):
    t_s: list[float]
    angle_deg: list[float]
    rate_deg_s: list[float]
    phases: list[dict[str, Any]]
    duration_s: float
    peak_rate_deg_s: float
    prediction: dict[str, Any] | None = Field(None, description="the admission's prediction, with a controller")
    plan: dict[str, Any] | None = Field(None, description="a planned trajectory's moves: durations, rates, limits")


class CompareRun(Out):
    id: int
    controller: str
    payload_kg: float
    t_s: list[float]  # from the start of the lift
    angle_deg: list[float | None]
    angle_desired_deg: list[float | None]
    nu: float | None
    omega: float | None
    j: float | None


class CompareOut(Out):
    runs: list[CompareRun]
    weights: dict[str, float]


__all__ = ["Angle", "Finite", "PayloadChangeSpec"]
