"""Request and response bodies of the REST API."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from app.schemas.motion import Angle, Finite, LiftHoldReturnSpec, Payload, PayloadChangeSpec, TrajectorySpec

ControllerName = Literal["pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy"]
# null turns off a gain that can be off (an integral bound); NaN and infinity are refused
GainValues = Annotated[dict[Annotated[str, Field(max_length=40)], Finite | None], Field(max_length=20)]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


class TokenOut(BaseModel):
    access_token: str
    token_type: str = "bearer"
    role: str
    username: str


class GainInfo(BaseModel):
    unit: str
    min: float
    max: float
    default: float | None  # None: off (an unbounded limit)
    doc: str
    off_at_inf: bool


class ControllerInfo(BaseModel):
    name: str
    gains: dict[str, GainInfo]


class ControllerPut(_In):
    controller: ControllerName
    gains: GainValues = Field(default_factory=dict)


class GainsPatch(_In):
    gains: GainValues = Field(min_length=1)


class AckOut(BaseModel):
    seq: int
    tick: int
    applied: dict[str, Any]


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


class EventOut(BaseModel):
    id: int
    at: datetime
    tick: int | None
    kind: str
    actor: str
    data: dict[str, Any]
    t_s: float | None = None  # seconds from the start of the run


class RunOut(BaseModel):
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
    events: list[EventOut] | None = None


class RunList(BaseModel):
    items: list[RunOut]
    total: int
    limit: int
    offset: int


class LowerIn(_In):
    target_angle_deg: Angle | None = None
    rate_deg_s: Annotated[float, Field(gt=0.0, le=10.0, allow_inf_nan=False)] = 5.0


class SimPayloadIn(_In):
    payload_kg: Payload
    ramp_s: Annotated[float, Field(ge=0.0, le=60.0, allow_inf_nan=False)] = 2.0


class PresetIn(_In):
    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[\w .+-]+$")]
    controller: ControllerName
    gains: GainValues


class PresetOut(BaseModel):
    id: int
    name: str
    controller: str
    gains: dict[str, Any]
    created_by: str
    created_at: datetime


class UserIn(_In):
    username: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
    password: Annotated[str, Field(min_length=8, max_length=256)]
    role: Literal["viewer", "operator", "admin"]


class UserOut(BaseModel):
    id: int
    username: str
    role: str
    created_at: datetime


class StatusOut(BaseModel):
    state: str
    reason: str
    controller: str
    gains: dict[str, Any]
    seq: int
    loop_health: dict[str, Any]
    driver: dict[str, Any]
    control_alive: bool
    current_run: int | None
    angle_deg: float | None
    pressure_kpa: float | None
    payload_kg: float | None
    telemetry_ring: str
    viser_port: int


class PreviewIn(_In):
    trajectory: TrajectorySpec
    rate_hz: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 20.0


class PreviewOut(BaseModel):
    t_s: list[float]
    angle_deg: list[float]
    rate_deg_s: list[float]
    phases: list[dict[str, Any]]
    duration_s: float
    peak_rate_deg_s: float


class CompareRun(BaseModel):
    id: int
    controller: str
    payload_kg: float
    t_s: list[float]  # from the start of the lift
    angle_deg: list[float | None]
    angle_desired_deg: list[float | None]
    nu: float | None
    omega: float | None
    j: float | None


class CompareOut(BaseModel):
    runs: list[CompareRun]
    weights: dict[str, float]


__all__ = ["Angle", "Finite", "PayloadChangeSpec"]
