"""Request and response bodies of the REST API."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, AwareDatetime, BaseModel, BeforeValidator, ConfigDict, Field

from app.schemas.motion import Angle, Finite, LiftHoldReturnSpec, Payload, PayloadChangeSpec, TrajectorySpec

ControllerName = Literal["pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy"]
Role = Literal["viewer", "operator", "admin"]
RunStatus = Literal["pending", "running", "completed", "stopped", "aborted", "failed"]
# a gain is a JSON number: strict, so that true is not taken for 1.0; null turns off a gain that can be off
# (an integral bound); NaN and infinity are refused
GainValue = Annotated[float, Field(strict=True, allow_inf_nan=False)]
GainValues = Annotated[dict[Annotated[str, Field(max_length=40)], GainValue | None], Field(max_length=20)]

# ids are INTEGER columns: 32 bits in PostgreSQL, so nothing larger may reach a query
MAX_ID = 2**31 - 1
MAX_OFFSET = 10**9
RowId = Annotated[int, Field(ge=1, le=MAX_ID)]
Offset = Annotated[int, Field(ge=0, le=MAX_OFFSET)]
UserName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


def _as_utc(value: datetime) -> datetime:
    # SQLite hands back naive datetimes; every one the service stores is UTC
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]

_RFC3339 = re.compile(r"^(\d{4})-(\d{2})-(\d{2})[Tt ](\d{2}):(\d{2}):(\d{2})(\.\d+)?([Zz]|[+-]\d{2}:\d{2})$")
# the range of what a query may mean; an instant outside it is taken as the nearest end, which selects the same
EARLIEST = datetime(1970, 1, 1, tzinfo=UTC)
LATEST = datetime(9000, 1, 1, tzinfo=UTC)


def _rfc3339(value: object) -> datetime:
    # pydantic alone would also take a number as UNIX time, or a date-time without its offset: a query must
    # say which instant it means
    match = _RFC3339.match(value) if isinstance(value, str) else None
    if match is None:
        raise ValueError("must be an RFC 3339 date-time with its offset, e.g. 2026-12-12T02:26:09Z")
    text = match.string.upper().replace("Z", "+00:00").replace(" ", "T")
    if match.group(6) == "60":  # a leap second reads as the second before it
        text = text[:17] + "59" + text[19:]
    try:
        parsed = datetime.fromisoformat(text)
    except ValueError as exc:
        raise ValueError(f"not a date-time: {exc}") from None
    try:
        return min(max(parsed, EARLIEST), LATEST).astimezone(UTC)
    except OverflowError:  # year 1 or 9999 shifted by its offset past what datetime holds
        return EARLIEST if parsed.year < 5000 else LATEST


QueryDatetime = Annotated[AwareDatetime, BeforeValidator(_rfc3339)]


def _run_ids(text: str) -> list[int]:
    ids = [int(i) for i in text.split(",")]
    if any(not 1 <= i <= MAX_ID for i in ids):
        raise ValueError(f"each run id lies in 1..{MAX_ID}")
    return ids


RunIds = Annotated[
    str,
    Field(pattern=r"^[1-9][0-9]{0,8}(,[1-9][0-9]{0,8}){0,19}$", description="comma-separated run ids, up to 20"),
    AfterValidator(_run_ids),
]


class ErrorOut(BaseModel):
    detail: str


class FieldError(BaseModel):
    loc: list[str | int]
    msg: str
    type: str
    input: Any = None


class ValidationErrorOut(BaseModel):
    detail: list[FieldError]


_ERRORS: dict[int, tuple[type[BaseModel], str]] = {
    401: (ErrorOut, "No valid bearer token (or a wrong user name or password)"),
    403: (ErrorOut, "The signed-in user's role does not allow this"),
    404: (ErrorOut, "No such resource"),
    409: (ErrorOut, "Valid, but refused in the current state"),
    413: (ErrorOut, "Request body over the size limit"),
    422: (ValidationErrorOut, "Invalid input: each error names its field and the reason"),
    429: (ErrorOut, "Too many failed sign-ins from this address for this user; see Retry-After"),
    503: (ErrorOut, "The control process is not available"),
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI entries of the error statuses a route may answer, with their body's schema."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        model, description = _ERRORS[code]
        entry: dict[str, Any] = {"model": model, "description": description}
        if code == 429:
            entry["headers"] = {"Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}}
        if code == 401:
            entry["headers"] = {"WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}}
        out[code] = entry
    return out


class _In(BaseModel):
    # strict: a JSON boolean or string is not taken for a number
    model_config = ConfigDict(extra="forbid", strict=True)


class TokenOut(BaseModel):
    access_token: str
    token_type: str = "bearer"
    role: Role
    username: str


class MeOut(BaseModel):
    username: str
    role: Role


class View3dOut(BaseModel):
    path: str  # where the 3D view is served, now that the cookie for it is set


class TicketOut(BaseModel):
    ticket: str
    expires_in_s: float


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


class EventOut(BaseModel):
    id: int
    at: UtcDatetime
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
    created_at: UtcDatetime
    started_at: UtcDatetime | None
    ended_at: UtcDatetime | None
    start_tick: int | None
    end_tick: int | None
    sample_count: int
    metrics: dict[str, Any] | None
    feed_payload_estimate: bool = Field(False, description="the model was fed the online payload estimate")
    schedule: dict[str, Any] | None = Field(None, description="the stored gain schedule it ran on: name, version")
    events: list[EventOut] | None = None


class RunList(BaseModel):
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


class PresetOut(BaseModel):
    id: int
    name: str
    controller: str
    gains: dict[str, Any]
    created_by: str
    created_at: UtcDatetime


Password = Annotated[str, Field(min_length=8, max_length=256)]


class UserIn(_In):
    username: UserName
    password: Password
    role: Role


class UserPatch(_In):
    role: Role | None = None
    password: Password | None = None


class UserOut(BaseModel):
    id: int
    username: str
    role: Role
    created_at: UtcDatetime


class AuditOut(BaseModel):
    id: int
    at: UtcDatetime
    actor: str
    action: str
    request: dict[str, Any]
    outcome: str
    detail: str | None


class TelemetryOut(BaseModel):
    run_id: int
    every: int
    columns: dict[str, list[float | None]]


class StatusOut(BaseModel):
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
