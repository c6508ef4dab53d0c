"""Typed, bounded gains of each controller kind, and their packing into the kernel's gain vector."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcore.controllers import kernel as k
from pamcore.params import ParameterError, bounded, check_bounds, describe


@dataclass(frozen=True, kw_only=True)
class PIDGains:
    """Eq 9 on the angle error in rad; output low-passed. Paper's best at 23 kg: 1.4, 2.5, 0."""

    k_p: float = bounded(1.4, "V/rad", 0.0, 50.0, "proportional gain")
    k_i: float = bounded(2.5, "V/(rad s)", 0.0, 50.0, "integral gain")
    k_d: float = bounded(0.0, "V s/rad", 0.0, 10.0, "derivative gain")
    integral_limit_v: float = bounded(
        math.inf,
        "V",
        0.0,
        5.0,
        "bound on |k_I * integral|; inf: off",
        off_at_inf=True,
    )
    derivative_on_measurement: float = bounded(0.0, "-", 0.0, 1.0, "1: derivative of -theta, not of e")
    output_cutoff_hz: float = bounded(5.0, "Hz", 0.1, 500.0, "output low-pass")
    rate_cutoff_hz: float = bounded(10.0, "Hz", 0.1, 500.0, "low-pass of the derivative")

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, kw_only=True)
class FuzzyGains:
    """Table 1 with inputs e/g1, e_dot/g2 and output h * COG. Paper's best at 23 kg: 0.45, 0.6, 0.65."""

    g1: float = bounded(0.45, "rad", 1e-3, 10.0, "error scale (divides)")
    g2: float = bounded(0.6, "rad/s", 1e-3, 50.0, "error-rate scale (divides)")
    h: float = bounded(0.65, "V", 0.0, 5.0, "output scale (multiplies)")
    output_cutoff_hz: float = bounded(5.0, "Hz", 0.1, 500.0, "output low-pass")
    rate_cutoff_hz: float = bounded(10.0, "Hz", 0.1, 500.0, "low-pass of the error rate")
    max_union: float = bounded(0.0, "-", 0.0, 1.0, "1: max-union centroid instead of sum of areas")

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, kw_only=True)
class FeedforwardGains:
    k_m: float = bounded(0.5, "1/s", 0.0, 20.0, "pressure convergence gain of P_d_dot = -k_M (P - P_d)")

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, kw_only=True)
class FeedforwardPIDGains:
    k_m: float = bounded(0.5, "1/s", 0.0, 20.0, "pressure convergence gain")
    k_p: float = bounded(5.0, "V/rad", 0.0, 50.0, "proportional gain")
    k_i: float = bounded(2.0, "V/(rad s)", 0.0, 50.0, "integral gain")
    k_d: float = bounded(0.0, "V s/rad", 0.0, 10.0, "derivative gain")
    integral_limit_v: float = bounded(
        math.inf,
        "V",
        0.0,
        5.0,
        "bound on |k_I * integral|; inf: off",
        off_at_inf=True,
    )
    derivative_on_measurement: float = bounded(0.0, "-", 0.0, 1.0, "1: derivative of -theta, not of e")
    output_cutoff_hz: float = bounded(5.0, "Hz", 0.1, 500.0, "feedback output low-pass")
    rate_cutoff_hz: float = bounded(10.0, "Hz", 0.1, 500.0, "low-pass of the derivative")

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, kw_only=True)
class FeedforwardFuzzyGains:
    k_m: float = bounded(0.5, "1/s", 0.0, 20.0, "pressure convergence gain")
    g1: float = bounded(0.4, "rad", 1e-3, 10.0, "error scale (divides)")
    g2: float = bounded(0.3, "rad/s", 1e-3, 50.0, "error-rate scale (divides)")
    h: float = bounded(0.7, "V", 0.0, 5.0, "output scale (multiplies)")
    output_cutoff_hz: float = bounded(5.0, "Hz", 0.1, 500.0, "feedback output low-pass")
    rate_cutoff_hz: float = bounded(10.0, "Hz", 0.1, 500.0, "low-pass of the error rate")
    max_union: float = bounded(0.0, "-", 0.0, 1.0, "1: max-union centroid instead of sum of areas")

    def __post_init__(self) -> None:
        _check(self)


Gains = PIDGains | FuzzyGains | FeedforwardGains | FeedforwardPIDGains | FeedforwardFuzzyGains
GainChanges = Mapping[str, float | None]  # None: off, for a gain that can be off

_SLOTS = {
    "k_p": k.G_KP,
    "k_i": k.G_KI,
    "k_d": k.G_KD,
    "integral_limit_v": k.G_INTEGRAL_LIMIT,
    "derivative_on_measurement": k.G_DERIVATIVE_ON_MEASUREMENT,
    "g1": k.G_G1,
    "g2": k.G_G2,
    "h": k.G_H,
    "k_m": k.G_KM,
    "output_cutoff_hz": k.G_OUTPUT_CUTOFF,
    "rate_cutoff_hz": k.G_RATE_CUTOFF,
    "max_union": k.G_DEFUZZIFICATION,
}


def _check(gains: Any) -> None:
    check_bounds(gains)
    for name in ("derivative_on_measurement", "max_union"):
        if hasattr(gains, name) and getattr(gains, name) not in (0.0, 1.0):
            raise ParameterError(name, "is a switch: 0 or 1")


def pack(gains: Gains) -> np.ndarray:
    """The kernel's gain vector; slots a kind does not use keep harmless values."""
    vector = np.zeros(k.G_SIZE)
    vector[k.G_INTEGRAL_LIMIT] = math.inf
    vector[k.G_G1] = vector[k.G_G2] = 1.0
    vector[k.G_OUTPUT_CUTOFF] = 5.0
    vector[k.G_RATE_CUTOFF] = 10.0
    for f in dataclasses.fields(gains):
        vector[_SLOTS[f.name]] = float(getattr(gains, f.name))
    return vector


def with_changes(gains: Gains, changes: GainChanges) -> Gains:
    """A copy with some gains changed; unknown names and bad values raise ParameterError.

    None turns off a gain that is off at infinity (an integral bound); for any other gain it is refused.
    """
    fields = {f.name: f for f in dataclasses.fields(gains)}
    values: dict[str, float] = {}
    for name, value in changes.items():
        if name not in fields:
            raise ParameterError(name, f"not a gain of this controller (has {sorted(fields)})")
        if value is None:
            if not fields[name].metadata.get("off_at_inf"):
                raise ParameterError(name, "must be a number")
            value = math.inf
        values[name] = value
    return dataclasses.replace(gains, **values)  # type: ignore[arg-type]


def schema(gains_type: type) -> dict[str, dict[str, Any]]:
    return describe(gains_type)
