"""Online payload estimate from angle and pressure through the model: the static torque balance whenever
the arm is nearly still.

At rest the muscle group's torque (eq 4/7 blended half and half, as the plant has it at zero velocity)
holds gravity, eq 8 with alpha = omega = 0:

    tau_m(P, theta) = (m_arm l_com + m l_arm) g sin(theta) + tau_f,   |tau_f| <= tau_c

so m = (tau_m / (g sin theta) - m_arm l_com) / l_arm, with a band of tau_c / (g sin theta l_arm) from
the static friction the model cannot see, and the pressure sensor's noise carried through d tau_m / dP.
The angle and pressure are low-passed (two first-order stages) before the balance; "still" is the
filtered angle's rate below a threshold for a while; the estimate is a running mean over the still time,
its confidence grows with that time and shrinks with the band, and decays while the arm moves (the
payload may change during a motion). Near theta = 0 gravity holds no torque and there is no estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from pamcore import layout as ix
from pamcore.arm import joint_geometry
from pamcore.muscle import muscle_state
from pamcore.params import bounded, check_bounds
from pamcore.plant import PlantParams, group_torque

AT_REST = 0.5  # the eq 4/7 blend at zero velocity
SIGMA_REFERENCE_KG = 1.0  # a band of this size halves the confidence

# slots of the parameter vector
E_CUTOFF = 0
E_STILL_RATE = 1
E_STILL_TIME = 2
E_AVERAGE = 3
E_DECAY = 4
E_MIN_SIN = 5
E_PRESSURE_SIGMA = 6
E_SIZE = 7
# slots of the state vector
X_THETA_1 = 0
X_THETA_2 = 1
X_P_1 = 2
X_P_2 = 3
X_RATE = 4
X_STILL_FOR = 5
X_ESTIMATE = 6
X_SIGMA = 7
X_CONFIDENCE = 8
X_PRIMED = 9
X_PREVIOUS = 10
X_SIZE = 11


@dataclass(frozen=True, kw_only=True)
class EstimatorParams:
    cutoff_hz: float = bounded(2.0, "Hz", 0.05, 100.0, "low-pass of angle and pressure (two first-order stages)")
    still_rate_rad_s: float = bounded(0.03, "rad/s", 1e-4, 1.0, "|filtered angle rate| below this is still")
    still_time_s: float = bounded(0.5, "s", 0.0, 10.0, "still this long before the balance counts")
    average_s: float = bounded(0.5, "s", 0.01, 60.0, "time constant of the running mean while still")
    decay_s: float = bounded(5.0, "s", 0.1, 600.0, "confidence time constant while moving")
    min_sin: float = bounded(0.2, "-", 0.01, 1.0, "no estimate where sin(theta) is below this")
    pressure_sigma_pa: float = bounded(2000.0, "Pa", 0.0, 1e5, "pressure sensor noise, 1 sigma")

    def __post_init__(self) -> None:
        check_bounds(self)

    def pack(self) -> np.ndarray:
        v = np.zeros(E_SIZE)
        v[E_CUTOFF] = self.cutoff_hz
        v[E_STILL_RATE] = self.still_rate_rad_s
        v[E_STILL_TIME] = self.still_time_s
        v[E_AVERAGE] = self.average_s
        v[E_DECAY] = self.decay_s
        v[E_MIN_SIN] = self.min_sin
        v[E_PRESSURE_SIGMA] = self.pressure_sigma_pa
        return v


@njit(cache=True)
def static_payload(theta: float, pressure_gauge: float, model: np.ndarray) -> tuple[float, float, float]:
    """(payload [kg], friction half-band [kg], d payload / d pressure [kg/Pa]) from the static torque
    balance at theta with the muscles at pressure_gauge; nan where sin(theta) <= 0."""
    s = math.sin(theta)
    if s <= 0.0:
        return math.nan, math.inf, math.nan
    dl, moment_arm = joint_geometry(theta, model)
    ideal, bracket, elastic, _, _ = muscle_state(dl, model)
    torque = group_torque(pressure_gauge, AT_REST, moment_arm, ideal, bracket, elastic, model)
    step = 100.0
    torque_up = group_torque(pressure_gauge + step, AT_REST, moment_arm, ideal, bracket, elastic, model)
    lever = model[ix.GRAVITY] * s * model[ix.L_ARM]
    payload = (torque / (model[ix.GRAVITY] * s) - model[ix.M_ARM] * model[ix.L_COM]) / model[ix.L_ARM]
    return payload, model[ix.COULOMB_TAU] / lever, (torque_up - torque) / step / lever


@njit(cache=True)
def estimate_step(
    state: np.ndarray, params: np.ndarray, model: np.ndarray, theta_m: float, pressure_m: float, dt: float
) -> None:
    """Advance the estimator by one tick on the measured angle [rad] and gauge pressure [Pa]; the estimate,
    its 1-sigma [kg] and confidence (0..1) are in state[X_ESTIMATE], state[X_SIGMA], state[X_CONFIDENCE]."""
    tau = 1.0 / (2.0 * math.pi * params[E_CUTOFF])
    a = dt / (tau + dt)
    if state[X_PRIMED] == 0.0:
        state[X_THETA_1] = state[X_THETA_2] = state[X_PREVIOUS] = theta_m
        state[X_P_1] = state[X_P_2] = pressure_m
        state[X_RATE] = 0.0
        state[X_STILL_FOR] = 0.0
        state[X_ESTIMATE] = math.nan
        state[X_SIGMA] = math.inf
        state[X_CONFIDENCE] = 0.0
        state[X_PRIMED] = 1.0
    state[X_THETA_1] += a * (theta_m - state[X_THETA_1])
    state[X_THETA_2] += a * (state[X_THETA_1] - state[X_THETA_2])
    state[X_P_1] += a * (pressure_m - state[X_P_1])
    state[X_P_2] += a * (state[X_P_1] - state[X_P_2])
    state[X_RATE] = (state[X_THETA_2] - state[X_PREVIOUS]) / dt
    state[X_PREVIOUS] = state[X_THETA_2]
    theta = state[X_THETA_2]
    if abs(state[X_RATE]) > params[E_STILL_RATE] or math.sin(theta) < params[E_MIN_SIN]:
        state[X_STILL_FOR] = 0.0
        state[X_CONFIDENCE] *= math.exp(-dt / params[E_DECAY])
        return
    state[X_STILL_FOR] += dt
    counted = state[X_STILL_FOR] - params[E_STILL_TIME]
    if counted <= 0.0:
        state[X_CONFIDENCE] *= math.exp(-dt / params[E_DECAY])
        return
    payload, band, per_pa = static_payload(theta, state[X_P_2], model)
    if not math.isfinite(payload):
        return
    # the running mean restarts with each still period (the payload may have changed while moving)
    w = min(1.0, dt / min(counted, params[E_AVERAGE]))
    state[X_ESTIMATE] = payload if counted <= dt or not math.isfinite(state[X_ESTIMATE]) else state[X_ESTIMATE]
    state[X_ESTIMATE] += w * (payload - state[X_ESTIMATE])
    # a friction band is uniform: sigma = band / sqrt(3); pressure noise after two filter stages
    noise = abs(per_pa) * params[E_PRESSURE_SIGMA] * math.sqrt(a / 2.0)
    sigma = math.sqrt(band * band / 3.0 + noise * noise)
    state[X_SIGMA] = sigma
    settled = 1.0 - math.exp(-counted / params[E_AVERAGE])
    state[X_CONFIDENCE] = settled / (1.0 + (sigma / SIGMA_REFERENCE_KG) ** 2)


class PayloadEstimator:
    """Python face of the estimator: one per run or per control process, with its own memory."""

    def __init__(self, model: PlantParams | None = None, params: EstimatorParams | None = None) -> None:
        self.model = (model or PlantParams()).pack()
        self.params = (params or EstimatorParams()).pack()
        self.state = np.zeros(X_SIZE)

    def reset(self) -> None:
        self.state[:] = 0.0

    def step(self, theta_m: float, pressure_m: float, dt: float) -> tuple[float, float, float]:
        """(estimate [kg] or nan, 1-sigma [kg], confidence 0..1) after this tick."""
        estimate_step(self.state, self.params, self.model, theta_m, pressure_m, dt)
        return float(self.state[X_ESTIMATE]), float(self.state[X_SIGMA]), float(self.state[X_CONFIDENCE])

    def run(self, theta_m: np.ndarray, pressure_m: np.ndarray, dt: float) -> np.ndarray:
        """(ticks, 3) estimate, sigma, confidence over recorded signals (the same as stepping them)."""
        out = np.empty((theta_m.size, 3))
        for i in range(theta_m.size):
            out[i] = self.step(float(theta_m[i]), float(pressure_m[i]), dt)
        return out


@dataclass(frozen=True, kw_only=True)
class FeedPolicy:
    """How an estimate replaces the typed payload in the feedforward (and the schedule): once its confidence
    reaches `min_confidence` the estimate is latched (kept through motions, until a newer confident one),
    and the payload the model is told moves toward it at most `max_rate_kg_s`, so the feedforward does not jump."""

    min_confidence: float = bounded(0.5, "-", 0.0, 1.0, "confidence from which an estimate is used")
    max_rate_kg_s: float = bounded(20.0, "kg/s", 0.1, 1000.0, "rate limit of the payload the model is told")

    def __post_init__(self) -> None:
        check_bounds(self)


def fed_payload(
    policy: FeedPolicy,
    typed_kg: float,
    told_kg: float,
    latched_kg: float,
    estimate: tuple[float, float, float],
    dt: float,
) -> tuple[float, float]:
    """(payload to tell the model this tick, latched estimate) from the last tick's and the estimator's output."""
    value, _sigma, confidence = estimate
    if math.isfinite(value) and confidence >= policy.min_confidence:
        latched_kg = max(value, 0.0)
    goal = latched_kg if math.isfinite(latched_kg) else typed_kg
    step = policy.max_rate_kg_s * dt
    return told_kg + min(max(goal - told_kg, -step), step), latched_kg


def handover(controller: Any, reference: Any, measurement: Any, old_kg: float, new_kg: float) -> None:
    """Bumpless change of the payload the feedforward is told: a PID's integral gives up what the
    feedforward gains (both in volts, at this tick's reference and measurement), so the command does not
    step and the integral does not have to unwind what it held for the payload the model lacked."""
    from pamcore.controllers import kernel as k

    if old_kg == new_kg or not (k.uses_feedforward(controller.kind) and k.uses_pid(controller.kind)):
        return
    km, model = controller.gain_vector[k.G_KM], controller.model_vector
    args = (reference.theta, reference.omega, reference.alpha, measurement.pressure_gauge)
    u_old, _ = k.feedforward(km, model, *args, old_kg)
    u_new, _ = k.feedforward(km, model, *args, new_kg)
    limit = controller.gain_vector[k.G_INTEGRAL_LIMIT]
    state = controller.state
    state[k.S_INTEGRAL] = min(max(state[k.S_INTEGRAL] - (u_new - u_old), -limit), limit)
    state[k.S_OUTPUT] -= u_new - u_old


@dataclass(frozen=True)
class EstimatedRun:
    t: np.ndarray
    theta_desired: np.ndarray
    theta: np.ndarray
    theta_measured: np.ndarray
    estimate: np.ndarray  # (ticks, 3): estimate, sigma, confidence
    told_kg: np.ndarray  # the payload the feedforward was told at each tick


def simulate_with_estimate(
    controller: Any,
    trajectory: Any,
    payload_kg: float,
    typed_kg: float,
    *,
    plant: PlantParams,
    feed: bool,
    policy: FeedPolicy | None = None,
    params: EstimatorParams | None = None,
    dt: float = 1e-3,
    seed: int = 0,
    bumpless: bool = True,
) -> EstimatedRun:
    """One closed-loop run, tick by tick as the control process runs it, with the estimator beside the
    controller; feed: tell the feedforward the estimate (FeedPolicy) instead of the typed payload."""
    from pamcore.controllers.base import Measurement, Reference
    from pamcore.plant import rk4_step
    from pamcore.sensing import delay_steps, delayed_command, sense, sensor_vector
    from pamcore.sim import initial_state

    policy = policy or FeedPolicy()
    estimator = PayloadEstimator(controller.model, params)
    ticks = int(round(trajectory.duration_s / dt))
    t = np.arange(ticks) * dt
    theta_d, omega_d, alpha_d = trajectory.sample(t)
    noise = np.random.default_rng(seed).standard_normal((ticks, 2))
    sensors, packed = sensor_vector(plant), plant.pack()
    queue = np.zeros(delay_steps(plant, dt) + 1)
    theta, omega, pressure = initial_state(plant, trajectory.start_rad, payload_kg)
    out_theta, out_meas = np.empty(ticks), np.empty(ticks)
    estimates, told = np.empty((ticks, 3)), np.empty(ticks)
    told_kg, latched = typed_kg, math.nan
    controller.reset()
    for i in range(ticks):
        theta_m, p_m = sense(theta, pressure, noise[i, 0], noise[i, 1], sensors)
        estimates[i] = estimator.step(theta_m, p_m, dt)
        reference = Reference(theta_d[i], omega_d[i], alpha_d[i])
        if feed:
            before = told_kg
            told_kg, latched = fed_payload(policy, typed_kg, told_kg, latched, tuple(estimates[i]), dt)
            if bumpless:
                handover(controller, reference, Measurement(theta_m, p_m, before), before, told_kg)
        told[i] = told_kg
        command = controller.update(t[i], dt, reference, Measurement(theta_m, p_m, told_kg))
        u_valve = delayed_command(queue, i, command.u)
        out_theta[i], out_meas[i] = theta, theta_m
        theta, omega, pressure = rk4_step(theta, omega, pressure, u_valve, payload_kg, dt, packed)
    return EstimatedRun(t, theta_d, out_theta, out_meas, estimates, told)
