"""What lies between the controller and the plant, written once for the batch simulator and the
stepwise rig: the sensors (angle quantised and noisy, pressure noisy) and the valve's transport delay.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from pamcore.plant import PlantParams

# slots of the sensor vector
SENSE_ANGLE_SIGMA = 0  # rad
SENSE_ANGLE_QUANTUM = 1  # rad
SENSE_PRESSURE_SIGMA = 2  # Pa
SENSE_P_ATM = 3  # Pa: the pressure sensor reads gauge
SENSE_STEPS_PER_RAD = 4  # 1 / quantum (0 without quantisation): the tick multiplies, not divides
SENSE_SIZE = 5


def sensor_vector(plant: PlantParams) -> np.ndarray:
    out = np.zeros(SENSE_SIZE)
    out[SENSE_ANGLE_SIGMA] = math.radians(plant.angle_noise_deg)
    out[SENSE_ANGLE_QUANTUM] = math.radians(plant.angle_quantum_deg)
    out[SENSE_PRESSURE_SIGMA] = plant.pressure_noise_pa
    out[SENSE_P_ATM] = plant.valve.atmosphere_pa
    quantum = out[SENSE_ANGLE_QUANTUM]
    out[SENSE_STEPS_PER_RAD] = 1.0 / quantum if quantum > 0.0 else 0.0
    return out


def delay_steps(plant: PlantParams, dt: float) -> int:
    """The valve-to-muscle transport delay in whole control ticks."""
    return round(plant.valve_delay_s / dt)


@njit(cache=True, error_model="numpy")
def sense_angle(theta: float, noise: float, sigma: float, quantum: float, steps_per_rad: float) -> float:
    value = theta + sigma * noise
    if quantum > 0.0:
        value = np.round(value * steps_per_rad) * quantum
    return value


@njit(cache=True, error_model="numpy")
def sense(
    theta: float, pressure_abs: float, noise_angle: float, noise_pressure: float, sensors: np.ndarray
) -> tuple[float, float]:
    """(measured angle [rad], measured gauge pressure [Pa]) from the true state and two unit normals."""
    theta_m = sense_angle(
        theta, noise_angle, sensors[SENSE_ANGLE_SIGMA], sensors[SENSE_ANGLE_QUANTUM], sensors[SENSE_STEPS_PER_RAD]
    )
    p_m = pressure_abs - sensors[SENSE_P_ATM] + sensors[SENSE_PRESSURE_SIGMA] * noise_pressure
    return theta_m, p_m


@njit(cache=True, error_model="numpy")
def delayed_command(queue: np.ndarray, tick: int, u: float) -> float:
    """Put tick's command into the delay line (a ring of delay + 1 slots) and return the one that
    reaches the orifice now: the command of delay ticks ago, or the closed centre before there was one."""
    slots = queue.shape[0]
    queue[tick % slots] = u
    return queue[(tick + 1) % slots] if tick >= slots - 1 else 0.0
