"""Closed-loop simulation at a fixed step: single runs with every signal, batches for tuning.

Each tick is pamcore.closed_loop.tick (sense, controller, transport delay, RK4); this module records
its signals. initial_state is pamcore.closed_loop's, kept importable from here.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from pamcore import closed_loop as cl
from pamcore import layout as ix
from pamcore.closed_loop import initial_state as initial_state  # its earlier home, kept importable
from pamcore.controllers import kernel as k
from pamcore.controllers.base import Controller
from pamcore.controllers.gains import Gains, pack
from pamcore.plant import PlantParams, default_plant
from pamcore.sensing import delay_steps, sensor_vector
from pamcore.trajectory import PayloadSchedule, Trajectory

# rows of the single-run output matrix
CHANNELS = (
    "theta_desired",
    "theta",
    "theta_measured",
    "omega",
    "pressure_gauge",
    "pressure_measured",
    "pressure_desired",
    "u",
    "u_feedforward",
    "u_feedback",
    "payload_kg",
)
(
    C_THETA_D,
    C_THETA,
    C_THETA_M,
    C_OMEGA,
    C_PRESSURE,
    C_PRESSURE_M,
    C_PRESSURE_D,
    C_U,
    C_U_FF,
    C_U_FB,
    C_PAYLOAD,
) = range(len(CHANNELS))


# nogil: the service's admission (app/services/admission.py) runs one of these in a request's thread, and
# the web process's event loop (its heartbeat to the control loop) must not wait for it
@njit(cache=True, nogil=True, error_model="numpy")
def _run(
    plant: np.ndarray,
    model: np.ndarray,
    kind: int,
    gains: np.ndarray,
    theta_d: np.ndarray,
    omega_d: np.ndarray,
    alpha_d: np.ndarray,
    payload: np.ndarray,
    payload_model: np.ndarray,
    noise: np.ndarray,
    sensors: np.ndarray,
    delay_ticks: int,
    dt: float,
    x0: np.ndarray,
    out: np.ndarray,
) -> None:
    """Simulate len(theta_d) ticks into out[CHANNELS, ticks]; sensors as pamcore.sensing.sensor_vector."""
    n = theta_d.shape[0]
    state = np.zeros(k.S_SIZE)
    terms = np.zeros(k.T_SIZE)
    queue = cl.delay_line(delay_ticks)
    x = x0.copy()
    p_atm = plant[ix.P_ATM]
    for i in range(n):
        out[C_THETA, i] = x[cl.X_THETA]
        out[C_OMEGA, i] = x[cl.X_OMEGA]
        out[C_PRESSURE, i] = x[cl.X_PRESSURE] - p_atm
        theta_m, p_m, u = cl.tick(
            x,
            queue,
            i,
            noise[i, cl.NOISE_ANGLE],
            noise[i, cl.NOISE_PRESSURE],
            payload[i],
            plant,
            sensors,
            kind,
            gains,
            state,
            model,
            theta_d[i],
            omega_d[i],
            alpha_d[i],
            payload_model[i],
            terms,
            dt,
        )
        out[C_THETA_D, i] = theta_d[i]
        out[C_THETA_M, i] = theta_m
        out[C_PRESSURE_M, i] = p_m
        out[C_PRESSURE_D, i] = terms[k.T_PRESSURE_DESIRED]
        out[C_U, i] = u
        out[C_U_FF, i] = terms[k.T_FEEDFORWARD]
        out[C_U_FB, i] = terms[k.T_FEEDBACK]
        out[C_PAYLOAD, i] = payload[i]


@njit(cache=True, parallel=True, error_model="numpy")
def _run_batch(
    plant: np.ndarray,
    model: np.ndarray,
    kind: int,
    gain_rows: np.ndarray,
    theta_d: np.ndarray,
    omega_d: np.ndarray,
    alpha_d: np.ndarray,
    payload_rows: np.ndarray,
    payload_model_rows: np.ndarray,
    payload_index: np.ndarray,
    noise: np.ndarray,
    sensors: np.ndarray,
    delay_ticks: int,
    dt: float,
    x0_rows: np.ndarray,
    theta_out: np.ndarray,
    theta_measured_out: np.ndarray,
    u_out: np.ndarray,
) -> None:
    runs = gain_rows.shape[0]
    n = theta_d.shape[0]
    for r in prange(runs):
        out = np.empty((len(CHANNELS), n))
        j = payload_index[r]
        _run(
            plant,
            model,
            kind,
            gain_rows[r],
            theta_d,
            omega_d,
            alpha_d,
            payload_rows[j],
            payload_model_rows[j],
            noise,
            sensors,
            delay_ticks,
            dt,
            x0_rows[j],
            out,
        )
        theta_out[r, :] = out[C_THETA]
        theta_measured_out[r, :] = out[C_THETA_M]
        u_out[r, :] = out[C_U]


@dataclass(frozen=True)
class SimulationResult:
    """Every signal of one run, sampled at the control ticks (SI; pressures gauge)."""

    t: np.ndarray
    theta_desired: np.ndarray
    theta: np.ndarray
    theta_measured: np.ndarray
    omega: np.ndarray
    pressure_gauge: np.ndarray
    pressure_measured: np.ndarray
    pressure_desired: np.ndarray
    u: np.ndarray
    u_feedforward: np.ndarray
    u_feedback: np.ndarray
    payload_kg: np.ndarray
    trajectory: Trajectory
    controller: str
    dt: float


@dataclass(frozen=True)
class BatchResult:
    t: np.ndarray
    theta_desired: np.ndarray
    theta: np.ndarray  # (runs, ticks), true angle
    theta_measured: np.ndarray  # (runs, ticks), what the angle sensor read (the signal a rig is scored on)
    u: np.ndarray  # (runs, ticks)
    payload_kg: np.ndarray  # (runs,) initial payload of each run
    trajectory: Trajectory
    dt: float


def _schedule(payload: PayloadSchedule | float) -> PayloadSchedule:
    return payload if isinstance(payload, PayloadSchedule) else PayloadSchedule(float(payload))


def simulate(
    controller: Controller,
    trajectory: Trajectory,
    payload: PayloadSchedule | float,
    *,
    plant: PlantParams | None = None,
    dt: float = 1e-3,
    seed: int = 0,
    model_payload_kg: float | None = None,
) -> SimulationResult:
    """One closed-loop run. The controller's feedforward assumes `model_payload_kg` (default: the
    initial payload, known a priori as in the paper); later payload changes are disturbances to it."""
    plant = plant if plant is not None else default_plant()
    schedule = _schedule(payload)
    t, theta_d, omega_d, alpha_d = cl.sample_reference(trajectory, dt)
    ticks = t.size
    payload_trace = schedule.sample(t)
    assumed = schedule.initial_kg if model_payload_kg is None else model_payload_kg
    out = np.empty((len(CHANNELS), ticks))
    controller.reset()
    _run(
        plant.pack(),
        controller.model_vector,
        controller.kind,
        controller.gain_vector,
        theta_d,
        omega_d,
        alpha_d,
        payload_trace,
        np.full(ticks, assumed),
        cl.noise_for(seed, ticks),
        sensor_vector(plant),
        delay_steps(plant, dt),
        dt,
        initial_state(plant, trajectory.start_rad, schedule.initial_kg),
        out,
    )
    signals = {name: out[i] for i, name in enumerate(CHANNELS)}
    return SimulationResult(t=t, trajectory=trajectory, controller=controller.name, dt=dt, **signals)


def simulate_batch(
    controller: Controller,
    gain_sets: Sequence[Gains],
    payloads_kg: list[float] | np.ndarray,
    trajectory: Trajectory,
    *,
    plant: PlantParams | None = None,
    payload_changes: tuple = (),
    dt: float = 1e-3,
    seed: int = 0,
) -> BatchResult:
    """Run each gain set at each payload (gain-major: run r = gain r // P at payload r % P), in parallel.

    All runs share one sensor-noise realisation, so differences between them come from the gains and
    payloads alone (common random numbers).
    """
    plant = plant if plant is not None else default_plant()
    payloads = np.asarray(payloads_kg, dtype=float)
    t, theta_d, omega_d, alpha_d = cl.sample_reference(trajectory, dt)
    ticks = t.size
    schedules = [PayloadSchedule(float(m), tuple(payload_changes)) for m in payloads]
    payload_rows = np.stack([s.sample(t) for s in schedules])
    model_rows = np.repeat(payloads[:, None], ticks, axis=1)
    x0_rows = np.stack([initial_state(plant, trajectory.start_rad, float(m)) for m in payloads])
    gain_rows = np.repeat(np.stack([pack(g) for g in gain_sets]), len(payloads), axis=0)
    payload_index = np.tile(np.arange(len(payloads)), len(gain_sets))
    runs = gain_rows.shape[0]
    theta_out = np.empty((runs, ticks))
    theta_measured_out = np.empty((runs, ticks))
    u_out = np.empty((runs, ticks))
    _run_batch(
        plant.pack(),
        controller.model_vector,
        controller.kind,
        gain_rows,
        theta_d,
        omega_d,
        alpha_d,
        payload_rows,
        model_rows,
        payload_index,
        cl.noise_for(seed, ticks),
        sensor_vector(plant),
        delay_steps(plant, dt),
        dt,
        x0_rows,
        theta_out,
        theta_measured_out,
        u_out,
    )
    return BatchResult(
        t=t,
        theta_desired=theta_d,
        theta=theta_out,
        theta_measured=theta_measured_out,
        u=u_out,
        payload_kg=payloads[payload_index],
        trajectory=trajectory,
        dt=dt,
    )
