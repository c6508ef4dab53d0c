"""The controllers by name: the paper's pid, fuzzy, ff, ff+pid, ff+fuzzy, and beyond it cascade."""

from __future__ import annotations

from typing import Any

from pamcore.controllers import gains as g
from pamcore.controllers import kernel as k
from pamcore.controllers.base import Controller
from pamcore.plant import PlantParams


class PIDController(Controller):
    name = "pid"
    kind = k.PID
    gains_type = g.PIDGains


class FuzzyController(Controller):
    name = "fuzzy"
    kind = k.FUZZY
    gains_type = g.FuzzyGains


class FeedforwardController(Controller):
    name = "ff"
    kind = k.FEEDFORWARD
    gains_type = g.FeedforwardGains


class FeedforwardPIDController(Controller):
    name = "ff+pid"
    kind = k.FEEDFORWARD_PID
    gains_type = g.FeedforwardPIDGains


class FeedforwardFuzzyController(Controller):
    name = "ff+fuzzy"
    kind = k.FEEDFORWARD_FUZZY
    gains_type = g.FeedforwardFuzzyGains


class CascadeController(Controller):
    name = "cascade"
    kind = k.CASCADE
    gains_type = g.CascadeGains


CONTROLLERS: dict[str, type[Controller]] = {
    cls.name: cls
    for cls in (
        PIDController,
        FuzzyController,
        FeedforwardController,
        FeedforwardPIDController,
        FeedforwardFuzzyController,
        CascadeController,
    )
}


def controller_class(name: str) -> type[Controller]:
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r}; choose one of {sorted(CONTROLLERS)}") from None


def make_controller(name: str, gains: g.GainChanges | None = None, model: PlantParams | None = None) -> Controller:
    """A controller by name with the paper's default gains, some of them overridden."""
    cls = controller_class(name)
    base = cls.gains_type()
    return cls(g.with_changes(base, gains or {}), model)


def gains_schema() -> dict[str, dict[str, Any]]:
    return {name: g.schema(cls.gains_type) for name, cls in CONTROLLERS.items()}
