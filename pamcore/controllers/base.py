"""The one controller interface: reset, update(t, dt, reference, measurement) -> command, bumpless align."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from pamcore.controllers import cascade
from pamcore.controllers import gains as gain_types
from pamcore.controllers import kernel as k
from pamcore.plant import PlantParams


@dataclass(frozen=True)
class Reference:
    theta: float
    omega: float = 0.0
    alpha: float = 0.0


@dataclass(frozen=True)
class Measurement:
    theta: float
    pressure_gauge: float
    payload_kg: float = 0.0  # known or estimated payload, used by the model-based feedforward


@dataclass(frozen=True)
class Command:
    """Valve command u [V] and the terms behind it."""

    u: float
    feedforward: float
    feedback: float
    p_term: float
    i_term: float
    d_term: float
    pressure_desired_gauge: float
    error_rate: float


class Controller:
    """A controller kind with its gains, its internal plant model and its memory."""

    name: str
    kind: int
    gains_type: type

    def __init__(self, gains: gain_types.Gains | None = None, model: PlantParams | None = None) -> None:
        self.gains: gain_types.Gains = gains if gains is not None else self.gains_type()
        if type(self.gains) is not self.gains_type:
            raise TypeError(f"{self.name} takes {self.gains_type.__name__}")
        self.model = model if model is not None else PlantParams()
        self.model_vector = self.model.pack()
        self.gain_vector = gain_types.pack(self.gains)
        self.state = np.zeros(k.S_SIZE)
        self._terms = np.zeros(k.T_SIZE)
        self._last_error = 0.0
        self._last: tuple[Reference, Measurement, float] | None = None

    def reset(self) -> None:
        self.state[:] = 0.0

    def update(self, t: float, dt: float, reference: Reference, measurement: Measurement) -> Command:
        """One tick. `t` is accepted for the interface; these controllers are time-invariant."""
        del t
        k.update(
            self.kind,
            self.gain_vector,
            self.state,
            self.model_vector,
            dt,
            reference.theta,
            reference.omega,
            reference.alpha,
            measurement.theta,
            measurement.pressure_gauge,
            measurement.payload_kg,
            self._terms,
        )
        self._last_error = reference.theta - measurement.theta
        tm = self._terms
        u = float(tm[k.T_U])
        self._last = (reference, measurement, u)
        return Command(
            u=u,
            feedforward=float(tm[k.T_FEEDFORWARD]),
            feedback=float(tm[k.T_FEEDBACK]),
            p_term=float(tm[k.T_P]),
            i_term=float(tm[k.T_I]),
            d_term=float(tm[k.T_D]),
            pressure_desired_gauge=float(tm[k.T_PRESSURE_DESIRED]),
            error_rate=float(tm[k.T_ERROR_RATE]),
        )

    def set_gains(self, gains: gain_types.Gains) -> None:
        """Live gain change without a jump: the integral is stored in volts, and a change of k_P is
        absorbed into it so the output continues from where it was."""
        if type(gains) is not self.gains_type:
            raise TypeError(f"{self.name} takes {self.gains_type.__name__}")
        old_kp = getattr(self.gains, "k_p", 0.0)
        new_kp = getattr(gains, "k_p", 0.0)
        if k.uses_pid(self.kind) and self.state[k.S_PRIMED]:
            self.state[k.S_INTEGRAL] -= (new_kp - old_kp) * self._last_error
        self.gains = gains
        self.gain_vector = gain_types.pack(gains)
        if self.kind == k.CASCADE and self._last is not None and self.state[cascade.S_CASCADE_PRIMED]:
            # the torque integral takes up what the new outer gains change; the payload estimate stays
            reference, measurement, u = self._last
            self._align_cascade(u, reference, measurement, float(self.state[k.S_ERROR_RATE]))

    def align(self, u_previous: float, reference: Reference, measurement: Measurement) -> None:
        """Bumpless start mid-run: set the memory so the first output continues u_previous."""
        self.reset()
        if self.kind == k.CASCADE:
            self.state[k.S_PREVIOUS_ERROR] = reference.theta - measurement.theta
            self.state[k.S_PREVIOUS_ANGLE] = measurement.theta
            self.state[k.S_PRIMED] = 1.0
            self._last_error = reference.theta - measurement.theta
            self._align_cascade(u_previous, reference, measurement, 0.0)
            return
        u_ff = 0.0
        if k.uses_feedforward(self.kind):
            u_ff, _ = k.feedforward(
                self.gain_vector[k.G_KM],
                self.model_vector,
                reference.theta,
                reference.omega,
                reference.alpha,
                measurement.pressure_gauge,
                measurement.payload_kg,
            )
        feedback = u_previous - u_ff if self.kind != k.FEEDFORWARD else 0.0
        error = reference.theta - measurement.theta
        self.state[k.S_OUTPUT] = feedback
        self.state[k.S_PREVIOUS_ERROR] = error
        self.state[k.S_PREVIOUS_ANGLE] = measurement.theta
        self.state[k.S_PRIMED] = 1.0
        if k.uses_pid(self.kind):
            limit = self.gain_vector[k.G_INTEGRAL_LIMIT]
            self.state[k.S_INTEGRAL] = float(np.clip(feedback - self.gain_vector[k.G_KP] * error, -limit, limit))
        self._last_error = error

    def _align_cascade(self, u: float, reference: Reference, measurement: Measurement, error_rate: float) -> None:
        cascade.align(
            self.gain_vector,
            self.state,
            self.model_vector,
            u,
            (reference.theta, reference.omega, reference.alpha),
            (measurement.theta, measurement.pressure_gauge, measurement.payload_kg),
            error_rate,
        )

    def describe_gains(self) -> dict[str, float]:
        return {f.name: float(getattr(self.gains, f.name)) for f in dataclasses.fields(self.gains)}
