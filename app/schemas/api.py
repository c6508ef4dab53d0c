"""Request and response bodies of the REST API."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Annotated, Any, Literal, Optional, Union, cast, get_args

from pydantic import (
    AfterValidator,
    AwareDatetime,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    create_model,
    field_validator,
)
from typing_extensions import TypedDict

from app.schemas.motion import Angle, Finite, LiftHoldReturnSpec, Payload, PayloadChangeSpec, TrajectorySpec
from pamcore.controllers.gains import SWITCHES
from pamcore.controllers.registry import gains_schema

ControllerName = Literal["pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy", "cascade"]
Role = Literal["viewer", "operator", "admin"]
RunStatus = Literal["pending", "running", "completed", "stopped", "aborted", "failed"]
AuditOutcome = Literal["applied", "refused", "invalid", "denied", "throttled", "error"]
# a gain is a JSON number: strict, so that true is not taken for 1.0; null turns off a gain that can be off
# (an integral bound); NaN and infinity are refused
GainValue = Annotated[float, Field(strict=True, allow_inf_nan=False)]
GainValues = Annotated[dict[Annotated[str, Field(max_length=40)], GainValue | None], Field(max_length=20)]


def _camel(controller: str) -> str:
    return "".join(part.capitalize() for part in controller.split("+"))


def _switch(value: float) -> float:
    if value not in (0.0, 1.0):
        raise ValueError("is a switch: 0 or 1")
    return value


_SWITCH = AfterValidator(_switch)


def _controller_gains(controller: str) -> Any:
    """The gains `controller` takes, each a JSON number within its bounds from pamcore's definitions (null
    turns off one that can be off), none other: a partial map, as the gains not named keep their values."""
    fields: dict[str, Any] = {}
    for name, info in gains_schema()[controller].items():
        about = f"{info['doc']} [{info['unit']}]"
        number = Annotated[float, Field(strict=True, ge=info["min"], le=info["max"], allow_inf_nan=False)]
        if name in SWITCHES:
            fields[name] = Annotated[number, Field(description=about, json_schema_extra={"enum": [0, 1]}), _SWITCH]
        elif info["off_at_inf"]:
            fields[name] = Annotated[Optional[number], Field(description=f"{about}; null: off")]  # noqa: UP045
        else:
            fields[name] = Annotated[number, Field(description=about)]
    typed: Any = cast(Any, TypedDict)(f"{_camel(controller)}Gains", fields, total=False)
    typed.__pydantic_config__ = ConfigDict(extra="forbid", strict=True)
    return typed


CONTROLLER_NAMES: tuple[str, ...] = get_args(ControllerName)
CONTROLLER_GAINS: dict[str, Any] = {name: _controller_gains(name) for name in CONTROLLER_NAMES}


def _one_per_controller(base: type[BaseModel], required: bool) -> Any:
    """`base` as a union discriminated on its `controller`: one member per controller, whose `gains` are
    that controller's (so the OpenAPI says which gains each controller takes, and their bounds)."""
    members = tuple(
        create_model(
            f"{base.__name__}{_camel(name)}",
            __base__=base,
            __doc__=base.__doc__,
            controller=(cast(Any, Literal)[name], ...),
            gains=(CONTROLLER_GAINS[name], ... if required else Field(default_factory=dict)),
        )
        for name in CONTROLLER_NAMES
    )
    return Annotated[Union[members], Field(discriminator="controller")]  # noqa: UP007 - a tuple of members


def _holding_all(value: Any) -> str | None:
    # the first controller that has every gain named: where a name is shared, its bounds are (test_bad_input)
    if not isinstance(value, dict):
        return None
    return next((name for name in CONTROLLER_NAMES if set(value) <= set(CONTROLLER_GAINS[name].__annotations__)), None)


def _any_of(schema: dict[str, Any]) -> None:
    # a map may hold gains of several controllers (k_p: pid, ff+pid): any of the members, not exactly one
    schema["anyOf"] = schema.pop("oneOf")
    schema.pop("discriminator", None)
    schema["minProperties"] = 1


# PATCH names no controller: the gains of some controller, checked against the active one by the service
if TYPE_CHECKING:
    AnyControllerGains = GainValues
else:
    AnyControllerGains = Annotated[
        Union[tuple(Annotated[CONTROLLER_GAINS[name], Tag(name)] for name in CONTROLLER_NAMES)],  # noqa: UP007
        Discriminator(
            _holding_all,
            custom_error_type="gains_of_no_controller",
            custom_error_message="no controller has all of these gains",
        ),
        Field(json_schema_extra=_any_of),
    ]

# ids are INTEGER columns: 32 bits in PostgreSQL, so nothing larger may reach a query
MAX_ID = 2**31 - 1
MAX_OFFSET = 10**9
RowId = Annotated[int, Field(ge=1, le=MAX_ID)]
Offset = Annotated[int, Field(ge=0, le=MAX_OFFSET)]
UserName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


class Out(BaseModel):
    """An answer's body. Its times say they are UTC (they end in Z): SQLite hands back naive datetimes, and
    every time the service stores is UTC. The one place that says so, for every answer's model."""

    @field_validator("*", mode="after")
    @classmethod
    def _utc(cls, value: Any) -> Any:
        if isinstance(value, datetime):
            return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
        return value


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


class ErrorOut(Out):
    detail: str


class FieldError(Out):
    loc: list[str | int]
    msg: str
    type: str
    input: Any = None


class ValidationErrorOut(Out):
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


class TokenOut(Out):
    access_token: str
    token_type: str = "bearer"
    role: Role
    username: str


class MeOut(Out):
    username: str
    role: Role


class View3dOut(Out):
    path: str  # where the 3D view is served, now that the cookie for it is set


class TicketOut(Out):
    ticket: str
    expires_in_s: float


class GainInfo(Out):
    unit: str
    min: float
    max: float
    default: float | None  # None: off (an unbounded limit)
    doc: str
    off_at_inf: bool


class ControllerInfo(Out):
    name: str
    gains: dict[str, GainInfo]


class ControllerPut(_In):
    controller: ControllerName
    gains: GainValues = Field(default_factory=dict)


if TYPE_CHECKING:  # each member is one
    ControllerPutIn = ControllerPut
else:
    ControllerPutIn = _one_per_controller(ControllerPut, required=False)


class GainsPatch(_In):
    gains: AnyControllerGains

    @field_validator("gains")
    @classmethod
    def _some(cls, gains: dict[str, Any]) -> dict[str, Any]:
        if not gains:
            raise ValueError("name at least one gain")
        return gains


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


Password = Annotated[str, Field(min_length=8, max_length=256)]


class UserIn(_In):
    username: UserName
    password: Password
    role: Role


class UserPatch(_In):
    role: Role | None = None
    password: Password | None = None


class UserOut(Out):
    id: int
    username: str
    role: Role
    created_at: datetime


class AuditOut(Out):
    id: int
    at: datetime
    actor: str
    action: str
    request: dict[str, Any]
    outcome: str
    detail: str | None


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
