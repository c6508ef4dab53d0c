"""The simulated rig one tick at a time, as a real-time driver sees it: command in, sensors out.

Same plant equations, transport delay and sensor model as the batch simulator (pamcore.sim), with the
payload changeable while it runs (a person getting in or out) and time passed in by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pamcore import sensing
from pamcore.plant import PlantParams, rk4_step
from pamcore.sim import initial_state

# what SimulatedRig.store() writes, in order: rad, rad/s, Pa (absolute), kg, kg, kg, s, s
STATE_FIELDS = (
    "theta",
    "omega",
    "pressure_abs",
    "payload_kg",
    "payload_from_kg",
    "payload_to_kg",
    "ramp_left_s",
    "ramp_s",
)
STATE_SIZE = len(STATE_FIELDS)


@dataclass(frozen=True)
class Sensors:
    theta: float  # rad, quantised and noisy
    pressure_gauge: float  # Pa, noisy


class SimulatedRig:
    def __init__(self, params: PlantParams, *, theta: float, payload_kg: float, dt: float, seed: int = 0) -> None:
        self.params = params
        self.packed = params.pack()
        self.dt = dt
        self._rng = np.random.default_rng(seed)
        self._delay_line = np.zeros(sensing.delay_steps(params, dt) + 1)
        self._tick = 0
        self._sensors = sensing.sensor_vector(params)
        self.payload_kg = payload_kg
        self._payload_from = payload_kg
        self._payload_to = payload_kg
        self._ramp_left_s = 0.0
        self._ramp_s = 0.0
        self.settle(theta, payload_kg)

    def settle(self, theta: float, payload_kg: float) -> None:
        """Put the arm at rest at theta with the pressure that holds payload_kg there."""
        self.theta, self.omega, self.pressure_abs = (float(v) for v in initial_state(self.params, theta, payload_kg))
        self.payload_kg = self._payload_from = self._payload_to = payload_kg
        self._ramp_left_s = 0.0

    def store(self, out: np.ndarray) -> None:
        """The arm's state into out[:STATE_SIZE] (see STATE_FIELDS): what a rig keeps when its controller
        restarts. The transport delay's queue is not kept: a restarted controller begins at the safe output."""
        out[0] = self.theta
        out[1] = self.omega
        out[2] = self.pressure_abs
        out[3] = self.payload_kg
        out[4] = self._payload_from
        out[5] = self._payload_to
        out[6] = self._ramp_left_s
        out[7] = self._ramp_s

    def restore(self, state: np.ndarray) -> None:
        """The arm as store() left it; refuses a state that is not finite or has a negative payload."""
        values = np.asarray(state[:STATE_SIZE], dtype=float)
        if values.shape != (STATE_SIZE,) or not np.all(np.isfinite(values)) or min(values[3:6]) < 0.0:
            raise ValueError(f"not a stored arm state: {values!r}")
        self.theta, self.omega, self.pressure_abs = float(values[0]), float(values[1]), float(values[2])
        self.payload_kg, self._payload_from, self._payload_to = float(values[3]), float(values[4]), float(values[5])
        self._ramp_left_s, self._ramp_s = float(values[6]), float(values[7])

    def change_payload(self, payload_kg: float, ramp_s: float) -> None:
        """Ramp the payload linearly to payload_kg over ramp_s (0: at once)."""
        self._payload_from = self.payload_kg
        self._payload_to = payload_kg
        self._ramp_s = ramp_s
        self._ramp_left_s = ramp_s
        if ramp_s <= 0:
            self.payload_kg = payload_kg

    def sense(self) -> Sensors:
        noise = self._rng.standard_normal(2)
        theta, pressure = sensing.sense(self.theta, self.pressure_abs, noise[0], noise[1], self._sensors)
        return Sensors(float(theta), float(pressure))

    def apply(self, u: float) -> None:
        """Queue command u [V] through the transport delay and advance the plant by one tick."""
        u_valve = sensing.delayed_command(self._delay_line, self._tick, u)
        self._tick += 1
        self.theta, self.omega, self.pressure_abs = rk4_step(
            self.theta, self.omega, self.pressure_abs, u_valve, self.payload_kg, self.dt, self.packed
        )
        if self._ramp_left_s > 0:
            self._ramp_left_s = max(self._ramp_left_s - self.dt, 0.0)
            done = 1.0 - self._ramp_left_s / self._ramp_s
            self.payload_kg = self._payload_from + done * (self._payload_to - self._payload_from)
