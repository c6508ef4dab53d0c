"""Typed, bounded gains of each controller kind, and their packing into the kernel's gain vector."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from pamcore.controllers import cascade
from pamcore.controllers import kernel as k
from pamcore.params import ParameterError, bounded, check_bounds, describe


def _k_m() -> Any:
    return bounded(0.5, "1/s", 0.0, 20.0, "pressure convergence gain of P_d_dot = -k_M (P - P_d)")


def _k_p(default: float) -> Any:
    return bounded(default, "V/rad", 0.0, 50.0, "proportional gain")


def _k_i(default: float) -> Any:
    return bounded(default, "V/(rad s)", 0.0, 50.0, "integral gain")


def _g1(default: float) -> Any:
    return bounded(default, "rad", 1e-3, 10.0, "error scale (divides)")


def _g2(default: float) -> Any:
    return bounded(default, "rad/s", 1e-3, 50.0, "error-rate scale (divides)")


def _h(default: float) -> Any:
    return bounded(default, "V", 0.0, 5.0, "output scale (multiplies)")


@dataclass(frozen=True, kw_only=True)
class _Checked:
    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, kw_only=True)
class PIDGains(_Checked):
    """Eq 9 on the angle error in rad; output low-passed. Paper's best at 23 kg: 1.4, 2.5, 0."""

    k_p: float = _k_p(1.4)
    k_i: float = _k_i(2.5)
    k_d: float = bounded(0.0, "V s/rad", 0.0, 10.0, "derivative gain")
    integral_limit_v: float = bounded(math.inf, "V", 0.0, 5.0, "bound on |k_I * integral|; inf: off", off_at_inf=True)
    derivative_on_measurement: float = bounded(0.0, "-", 0.0, 1.0, "1: derivative of -theta, not of e")
    output_cutoff_hz: float = bounded(5.0, "Hz", 0.1, 500.0, "low-pass of the feedback output")
    rate_cutoff_hz: float = bounded(10.0, "Hz", 0.1, 500.0, "low-pass of the error rate")


@dataclass(frozen=True, kw_only=True)
class FuzzyGains(_Checked):
    """Table 1 with inputs e/g1, e_dot/g2 and output h * COG. Paper's best at 23 kg: 0.45, 0.6, 0.65."""

    g1: float = _g1(0.45)
    g2: float = _g2(0.6)
    h: float = _h(0.65)
    output_cutoff_hz: float = bounded(5.0, "Hz", 0.1, 500.0, "low-pass of the feedback output")
    rate_cutoff_hz: float = bounded(10.0, "Hz", 0.1, 500.0, "low-pass of the error rate")
    max_union: float = bounded(0.0, "-", 0.0, 1.0, "1: max-union centroid instead of sum of areas")


@dataclass(frozen=True, kw_only=True)
class FeedforwardGains(_Checked):
    k_m: float = _k_m()


@dataclass(frozen=True, kw_only=True)
class FeedforwardPIDGains(PIDGains):
    """The paper's combined gains: k_P 5, k_I 2, k_D 0, with k_M."""

    k_m: float = _k_m()
    k_p: float = _k_p(5.0)
    k_i: float = _k_i(2.0)


@dataclass(frozen=True, kw_only=True)
class FeedforwardFuzzyGains(FuzzyGains):
    """The paper's combined gains: g1 0.4, g2 0.3, h 0.7, with k_M."""

    k_m: float = _k_m()
    g1: float = _g1(0.4)
    g2: float = _g2(0.3)
    h: float = _h(0.7)


@dataclass(frozen=True, kw_only=True)
class CascadeGains(_Checked):
    """Beyond the paper (docs/model.md §9): an outer computed-torque angle loop with a payload estimate over
    an inner loop on the measured pressure. One set for 0-45 kg: the outer loop acts on acceleration, which
    the model's inertia and gravity turn into torque for the payload at hand."""

    bandwidth_hz: float = bounded(1.6, "Hz", 0.05, 10.0, "natural frequency of the outer angle loop")
    damping: float = bounded(1.0, "-", 0.1, 5.0, "damping ratio of the outer angle loop")
    integral_hz: float = bounded(0.3, "Hz", 0.0, 5.0, "corner of the outer loop's torque integral; 0: none")
    # 15 and 80 Hz rather than 30 and 40 Hz: as smooth and as close (RMS within 0.02 deg), and 2-4 ms of
    # dead time more than the model's (a Modbus link's transaction) no longer makes the arm ring
    # (docs/model.md §9: omega 12.9 -> 4.7 at 0 kg on paper-sim + 4 ms)
    pressure_gain: float = bounded(15.0, "1/s", 0.0, 200.0, "inner loop: P_dot = k (P_d - P) on top of the model's")
    adaptation: float = bounded(200.0, "kg/(rad s)", 0.0, 2000.0, "payload estimate rate: dm/dt = k e sin(theta_d)")
    pressure_cutoff_hz: float = bounded(50.0, "Hz", 0.1, 500.0, "low-pass of the measured pressure")
    inertia_floor: float = bounded(2.0, "kg m^2", 0.0, 30.0, "least inertia the outer loop's feedback acts on")
    onset_s: float = bounded(
        0.2, "s", 0.0, 2.0, "time constant the model's branch and friction follow a starting motion by; 0: at once"
    )
    shaping_hz: float = bounded(1.5, "Hz", 0.0, 20.0, "natural frequency of the reference's shaping; 0: none")
    shaping_accel_deg_s2: float = bounded(
        120.0, "deg/s^2", 1.0, 1e4, "bound on the shaped reference's acceleration (a ramp's start is a step of rate)"
    )
    output_cutoff_hz: float = bounded(80.0, "Hz", 0.1, 500.0, "low-pass of the valve command")
    rate_cutoff_hz: float = bounded(10.0, "Hz", 0.1, 500.0, "low-pass of the error rate")


Gains = PIDGains | FuzzyGains | FeedforwardGains | FeedforwardPIDGains | FeedforwardFuzzyGains | CascadeGains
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
    "bandwidth_hz": cascade.G_BANDWIDTH,
    "damping": cascade.G_DAMPING,
    "integral_hz": cascade.G_INTEGRAL,
    "pressure_gain": cascade.G_PRESSURE,
    "adaptation": cascade.G_ADAPTATION,
    "pressure_cutoff_hz": cascade.G_PRESSURE_CUTOFF,
    "inertia_floor": cascade.G_INERTIA_FLOOR,
    "onset_s": cascade.G_ONSET,
    "shaping_hz": cascade.G_SHAPING,
    "shaping_accel_deg_s2": cascade.G_SHAPING_ACCEL,
}


# gains that are switches: 0 or 1, nothing between
SWITCHES = ("derivative_on_measurement", "max_union")


def _check(gains: Any) -> None:
    check_bounds(gains)
    for name in SWITCHES:
        if hasattr(gains, name) and getattr(gains, name) not in (0.0, 1.0):
            raise ParameterError(name, "is a switch: 0 or 1")


def pack(gains: Gains) -> np.ndarray:
    """The kernel's gain vector; slots a kind does not use keep harmless values."""
    vector = np.zeros(k.G_SIZE)
    vector[k.G_INTEGRAL_LIMIT] = math.inf
    vector[k.G_G1] = vector[k.G_G2] = 1.0
    vector[k.G_OUTPUT_CUTOFF] = 5.0
    vector[k.G_RATE_CUTOFF] = 10.0
    vector[cascade.G_PRESSURE_CUTOFF] = 50.0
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
