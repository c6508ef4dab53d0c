"""The simulated rig one tick at a time, as a real-time driver sees it: command in, sensors out.

The tick of pamcore.closed_loop (the simulator's), with the controller outside: the payload changeable
while it runs (a person getting in or out) and time passed in by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pamcore import closed_loop as cl
from pamcore import sensing
from pamcore.plant import PlantParams

# what SimulatedRig.store() writes, in order: the plant state (pamcore.closed_loop.PLANT_FIELDS: rad,
# rad/s, Pa absolute, then any plant memory), then kg, kg, kg, s, s
PAYLOAD_FIELDS = ("payload_kg", "payload_from_kg", "payload_to_kg", "ramp_left_s", "ramp_s")
STATE_FIELDS = cl.PLANT_FIELDS + PAYLOAD_FIELDS
STATE_SIZE = len(STATE_FIELDS)
_P = cl.X_SIZE  # where the payload fields begin


@dataclass(frozen=True)
class Sensors:
    theta: float  # rad, quantised and noisy
    pressure_gauge: float  # Pa, noisy


class SimulatedRig:
    """One tick split where a driver sits: sense() before the controller, apply(u) after it; the two
    halves of pamcore.closed_loop.tick, with the noise of the seed drawn tick by tick."""

    def __init__(self, params: PlantParams, *, theta: float, payload_kg: float, dt: float, seed: int = 0) -> None:
        self.params = params
        self.packed = params.pack()
        self.dt = dt
        self._noise = cl.NoiseStream(seed)
        self._delay_line = cl.delay_line(sensing.delay_steps(params, dt))
        self._tick = 0
        self._sensors = sensing.sensor_vector(params)
        self.state = cl.plant_state(theta, 0.0, 0.0)
        self.payload_kg = payload_kg
        self._payload_from = payload_kg
        self._payload_to = payload_kg
        self._ramp_left_s = 0.0
        self._ramp_s = 0.0
        self.settle(theta, payload_kg)

    @property
    def theta(self) -> float:
        return float(self.state[cl.X_THETA])

    @property
    def omega(self) -> float:
        return float(self.state[cl.X_OMEGA])

    @property
    def pressure_abs(self) -> float:
        return float(self.state[cl.X_PRESSURE])

    def settle(self, theta: float, payload_kg: float) -> None:
        """Put the arm at rest at theta with the pressure that holds payload_kg there."""
        self.state = cl.initial_state(self.params, theta, payload_kg)
        self.payload_kg = self._payload_from = self._payload_to = payload_kg
        self._ramp_left_s = 0.0

    def store(self, out: np.ndarray) -> None:
        """The arm's state into out[:STATE_SIZE] (see STATE_FIELDS): what a rig keeps when its controller
        restarts. The transport delay's queue is not kept: a restarted controller begins at the safe output."""
        out[:_P] = self.state
        out[_P] = self.payload_kg
        out[_P + 1] = self._payload_from
        out[_P + 2] = self._payload_to
        out[_P + 3] = self._ramp_left_s
        out[_P + 4] = self._ramp_s

    def restore(self, state: np.ndarray) -> None:
        """The arm as store() left it; refuses a state that is not finite or has a negative payload."""
        values = np.asarray(state[:STATE_SIZE], dtype=float)
        if values.shape != (STATE_SIZE,) or not np.all(np.isfinite(values)) or min(values[_P : _P + 3]) < 0.0:
            raise ValueError(f"not a stored arm state: {values!r}")
        self.state = values[:_P].copy()
        self.payload_kg, self._payload_from, self._payload_to = (float(v) for v in values[_P : _P + 3])
        self._ramp_left_s, self._ramp_s = float(values[_P + 3]), float(values[_P + 4])

    def change_payload(self, payload_kg: float, ramp_s: float) -> None:
        """Ramp the payload linearly to payload_kg over ramp_s (0: at once)."""
        self._payload_from = self.payload_kg
        self._payload_to = payload_kg
        self._ramp_s = ramp_s
        self._ramp_left_s = ramp_s
        if ramp_s <= 0:
            self.payload_kg = payload_kg

    def sense(self) -> Sensors:
        noise = self._noise.draw()
        theta, pressure = cl.sense_plant(self.state, noise[cl.NOISE_ANGLE], noise[cl.NOISE_PRESSURE], self._sensors)
        return Sensors(float(theta), float(pressure))

    def apply(self, u: float) -> None:
        """Queue command u [V] through the transport delay and advance the plant by one tick."""
        cl.actuate(self.state, self._delay_line, self._tick, u, self.payload_kg, self.dt, self.packed)
        self._tick += 1
        if self._ramp_left_s > 0:
            self._ramp_left_s = max(self._ramp_left_s - self.dt, 0.0)
            done = 1.0 - self._ramp_left_s / self._ramp_s
            self.payload_kg = self._payload_from + done * (self._payload_to - self._payload_from)
