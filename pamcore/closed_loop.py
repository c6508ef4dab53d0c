"""The closed-loop tick, written once: sense -> controller -> transport delay -> RK4 step.

Every closed-loop run in pamcore takes its ticks from here: the single and batch simulator
(pamcore.sim), the scored tuning batch (pamcore.batch), the simulated rig a real-time driver steps
(pamcore.rig, which the payload estimator's run also steps) and, for its plant step, the open-loop
replay (pamcore.replay). Also here: what a run is started and fed with, the plant's initial state, the
sampled reference and the sensor-noise realisation of a seed.

The plant's state is a small float64 array (slots X_*), not three scalars, so that plant memory beyond
theta, omega and pressure (hysteresis) rides along by widening X_SIZE and plant_step, and every caller
carries it without change. Tick k reads the sensors at t_k, runs the controller, queues its command
through the delay line and integrates the plant over [t_k, t_k + dt] (docs/model.md). The tick and its
parts are inlined into each caller's loop, as the loops had them written out: no call per tick.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pamcore import hysteresis
from pamcore import layout as ix
from pamcore.controllers import kernel as k
from pamcore.plant import PlantParams, extension_weight, memory_step, rk4_step
from pamcore.sensing import delayed_command, sense
from pamcore.statics import hold_pressure
from pamcore.trajectory import Trajectory

# slots of the plant state
X_THETA = 0  # rad
X_OMEGA = 1  # rad/s
X_PRESSURE = 2  # Pa, absolute
X_MEMORY = 3  # the hysteresis memory's element deflections (pamcore.hysteresis), 0 at rest with no history
X_SIZE = X_MEMORY + hysteresis.MEMORY_SIZE
PLANT_FIELDS = ("theta", "omega", "pressure_abs", *(f"hysteresis_{i}" for i in range(hysteresis.MEMORY_SIZE)))
# columns of a noise realisation: unit normals of the angle and the pressure sensor
NOISE_ANGLE = 0
NOISE_PRESSURE = 1
NOISE_SIZE = 2


def plant_state(theta: float, omega: float, pressure_abs: float) -> np.ndarray:
    """The plant state with this angle, rate and absolute pressure (any memory at its value at rest)."""
    x = np.zeros(X_SIZE)
    x[X_THETA] = theta
    x[X_OMEGA] = omega
    x[X_PRESSURE] = pressure_abs
    return x


def initial_state(plant: PlantParams, theta: float, payload_kg: float) -> np.ndarray:
    """At rest at theta, with the pressure that holds the payload there (both force branches blended
    half and half, as the plant's hysteresis model has them at zero velocity)."""
    p = plant.pack()
    pressure = hold_pressure(plant, theta, payload_kg, extending=extension_weight(0.0, p))
    return plant_state(theta, 0.0, pressure + plant.valve.atmosphere_pa)


def tick_count(duration_s: float, dt: float) -> int:
    """Control ticks in a run of duration_s at step dt."""
    return int(round(duration_s / dt))


def sample_reference(trajectory: Trajectory, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, theta_d, omega_d, alpha_d) at the control ticks of the whole trajectory."""
    t = np.arange(tick_count(trajectory.duration_s, dt)) * dt
    theta_d, omega_d, alpha_d = trajectory.sample(t)
    return t, theta_d, omega_d, alpha_d


def noise_for(seed: int, ticks: int) -> np.ndarray:
    """The sensor-noise realisation of a seed: (ticks, NOISE_SIZE) unit normals, tick by tick."""
    return np.random.default_rng(seed).standard_normal((ticks, NOISE_SIZE))


class NoiseStream:
    """noise_for(seed, ...) drawn one tick at a time, for a run whose length is not known in advance:
    its k-th draw is row k of noise_for(seed, ticks) (numpy's generator fills arrays in order)."""

    def __init__(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def draw(self) -> np.ndarray:
        return self._rng.standard_normal(NOISE_SIZE)


@njit(cache=True, error_model="numpy", inline="always")
def sense_plant(x: np.ndarray, noise_angle: float, noise_pressure: float, sensors: np.ndarray) -> tuple[float, float]:
    """(measured angle [rad], measured gauge pressure [Pa]) of plant state x (pamcore.sensing)."""
    return sense(x[X_THETA], x[X_PRESSURE], noise_angle, noise_pressure, sensors)


@njit(cache=True, error_model="numpy", inline="always")
def plant_step(x: np.ndarray, u_valve: float, payload_kg: float, dt: float, plant: np.ndarray) -> None:
    """Advance plant state x in place by one RK4 step with u_valve [V] at the orifice, held over it (and
    its hysteresis memory with it, where the plant has one: pamcore.plant.memory_step)."""
    if plant[ix.HYST_TRAVEL] <= 0.0:
        # memory_step's own no-memory path, taken before the memory's view is made and passed to it:
        # a reference-counted array per tick otherwise
        x[X_THETA], x[X_OMEGA], x[X_PRESSURE] = rk4_step(
            x[X_THETA], x[X_OMEGA], x[X_PRESSURE], u_valve, payload_kg, dt, plant
        )
        return
    x[X_THETA], x[X_OMEGA], x[X_PRESSURE] = memory_step(
        x[X_THETA], x[X_OMEGA], x[X_PRESSURE], u_valve, payload_kg, dt, plant, x[X_MEMORY:]
    )


@njit(cache=True, error_model="numpy", inline="always")
def actuate(
    x: np.ndarray, queue: np.ndarray, tick: int, u: float, payload_kg: float, dt: float, plant: np.ndarray
) -> None:
    """Tick's command u [V] into the transport delay (queue: delay + 1 slots, pamcore.sensing), and the
    plant one step on in place with the command that reaches the orifice now."""
    plant_step(x, delayed_command(queue, tick, u), payload_kg, dt, plant)


@njit(cache=True, error_model="numpy", inline="always")
def tick(
    x: np.ndarray,
    queue: np.ndarray,
    i: int,
    noise_angle: float,
    noise_pressure: float,
    payload_kg: float,
    plant: np.ndarray,
    sensors: np.ndarray,
    kind: int,
    gains: np.ndarray,
    controller_state: np.ndarray,
    model: np.ndarray,
    theta_d: float,
    omega_d: float,
    alpha_d: float,
    model_payload_kg: float,
    terms: np.ndarray,
    dt: float,
) -> tuple[float, float, float]:
    """Tick i of a closed-loop run: sense x, run the controller (pamcore.controllers.kernel.update, its
    memory in controller_state, its terms into terms), queue its command and step x in place.

    Returns (measured angle [rad], measured gauge pressure [Pa], command u [V]); x before the call is
    the true state the sensors read at this tick.
    """
    theta_m, p_m = sense_plant(x, noise_angle, noise_pressure, sensors)
    u = k.update(
        kind, gains, controller_state, model, dt, theta_d, omega_d, alpha_d, theta_m, p_m, model_payload_kg, terms
    )
    actuate(x, queue, i, u, payload_kg, dt, plant)
    return theta_m, p_m, u


@njit(cache=True, error_model="numpy")
def delay_line(delay_ticks: int) -> np.ndarray:
    """An empty transport delay of delay_ticks whole ticks (the closed centre until the first command)."""
    return np.zeros(delay_ticks + 1)
