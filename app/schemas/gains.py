"""Controller names and their gains at the API: one schema per controller, with each gain's bounds, and
the bodies that choose a controller or change its gains."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated, Any, Literal, Union, cast, get_args

from pydantic import AfterValidator, BaseModel, ConfigDict, Discriminator, Field, Tag, create_model, field_validator
from typing_extensions import TypedDict

from app.schemas.common import Out, _In
from pamcore.controllers.gains import SWITCHES
from pamcore.controllers.registry import gains_schema

ControllerName = Literal["pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy", "cascade"]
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
            fields[name] = Annotated[number | None, Field(description=f"{about}; null: off")]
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
