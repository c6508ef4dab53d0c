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
