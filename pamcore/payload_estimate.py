"""Online payload estimate from angle and pressure through the model: the torque balance whenever the arm
is nearly still.

A still arm's muscle group holds gravity, eq 8 with alpha = 0 at the arm's (small) rate omega:

    tau_m(P, theta, blend(omega)) - tau_f(omega) = (m_arm l_com + m l_arm) g sin(theta)

so m = ((tau_m - tau_f) / (g sin theta) - m_arm l_com) / l_arm. "Nearly still" is not stopped: an arm
creeping at a few hundredths of a rad/s has its muscles well past the eq 4/7 midpoint (the plant's blend
at that rate), up to +-1.6 kg at 45 kg, so the blend and the friction are the plant's at the filtered
rate (balance_payload), not a fixed half and zero: that was the 1-3 kg scatter 3 s into a hold.
The balance's muscle force is the rig's, not the model's: paper-sim's muscles pull 0.95 of the model's,
with a 90-kPa deficit below 0.275 MPa (docs/model.md §2.1), which read 45 kg as 47.5. calibrate() fits
that force scale and deficit to holds at known payloads (calibration_holds() records them on a
simulated rig; a real one is held with weights). Sigma carries the friction band, the pressure noise
and what the force is not known to: the calibration's residual, or uncalibrated, 5 % of the force and
a deficit of up to 100 kPa. The angle and pressure are low-passed (two first-order stages) before the
balance; "still" is the filtered angle's rate below a threshold for a while; the estimate is a running
mean over the still time, its confidence grows with that time and shrinks with sigma, and decays while
the arm moves (the payload may change during a motion). Near theta = 0 gravity holds no torque and
there is no estimate.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from pamcore import layout as ix
from pamcore.arm import friction_torque, joint_geometry, payload_for_gravity_torque
from pamcore.controllers import kernel as k
from pamcore.muscle import muscle_state
from pamcore.params import ParameterError, bounded, check_bounds
from pamcore.plant import PlantParams, extension_weight, group_torque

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
E_MODEL_SIGMA = 7
E_FORCE_SIGMA = 8
E_DEFICIT_SIGMA = 9
E_SIZE = 10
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
    # the rig's muscles against the model's, from holds at known payloads (calibrate()); the plant's own
    # parametrisation of its mismatch (docs/model.md §2.1), so the balance is the rig's, not the model's
    force_scale: float = bounded(1.0, "-", 0.5, 1.5, "the rig's muscle force over the model's")
    low_pressure_deficit_pa: float = bounded(0.0, "Pa", 0.0, 2e5, "the rig's low-pressure force deficit")
    model_sigma_kg: float = bounded(0.0, "kg", 0.0, 20.0, "1 sigma of the calibrated balance at known payloads")
    # uncalibrated, the rig's muscles are the model's only to within docs/model.md §2.1's 5 %: the estimate
    # says so; calibrate() replaces this by what it measured (model_sigma_kg)
    force_sigma: float = bounded(0.05, "-", 0.0, 0.5, "1 sigma of the rig's muscle force about the balance's")
    deficit_sigma_pa: float = bounded(1e5, "Pa", 0.0, 3e5, "1 sigma of the rig's low-pressure force deficit")

    def __post_init__(self) -> None:
        check_bounds(self)

    def balance_model(self, model: PlantParams) -> np.ndarray:
        """The model vector the static balance uses: the model with the calibrated muscle force."""
        v = model.pack()
        v[ix.FORCE_SCALE] = self.force_scale
        v[ix.P_LOW_DEFICIT] = self.low_pressure_deficit_pa
        return v

    def pack(self) -> np.ndarray:
        v = np.zeros(E_SIZE)
        v[E_CUTOFF] = self.cutoff_hz
        v[E_STILL_RATE] = self.still_rate_rad_s
        v[E_STILL_TIME] = self.still_time_s
        v[E_AVERAGE] = self.average_s
        v[E_DECAY] = self.decay_s
        v[E_MIN_SIN] = self.min_sin
        v[E_PRESSURE_SIGMA] = self.pressure_sigma_pa
        v[E_MODEL_SIGMA] = self.model_sigma_kg
        v[E_FORCE_SIGMA] = self.force_sigma
        v[E_DEFICIT_SIGMA] = self.deficit_sigma_pa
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
    payload = payload_for_gravity_torque(torque, s, model)
    return payload, model[ix.COULOMB_TAU] / lever, (torque_up - torque) / step / lever


@njit(cache=True)
def balance_payload(theta: float, omega: float, pressure_gauge: float, model: np.ndarray) -> float:
    """Payload [kg] from the torque balance of an arm creeping at omega: the muscles' torque at the eq 4/7
    blend the plant has at that rate, less the friction at that rate, holds gravity (inertia is left out:
    a still arm's acceleration is noise). At omega = 0 this is static_payload's balance; nan where
    sin(theta) <= 0."""
    s = math.sin(theta)
    if s <= 0.0:
        return math.nan
    dl, moment_arm = joint_geometry(theta, model)
    ideal, bracket, elastic, _, _ = muscle_state(dl, model)
    torque = group_torque(pressure_gauge, extension_weight(omega, model), moment_arm, ideal, bracket, elastic, model)
    return payload_for_gravity_torque(torque - friction_torque(omega, model), s, model)


@njit(cache=True)
def estimate_step(
    state: np.ndarray, params: np.ndarray, model: np.ndarray, theta_m: float, pressure_m: float, dt: float
) -> None:
    """Advance the estimator by one tick on the measured angle [rad] and gauge pressure [Pa]; the estimate,
    its 1-sigma [kg] and confidence (0..1) are in state[X_ESTIMATE], state[X_SIGMA], state[X_CONFIDENCE]."""
    a = k.low_pass_coefficient(params[E_CUTOFF], dt)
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
    _, band, per_pa = static_payload(theta, state[X_P_2], model)
    # the balance at the filtered rate: a creeping arm's muscles are past the eq 4/7 midpoint (up to
    # +-1.6 kg at 45 kg) and its friction is not zero; still means slow, not stopped
    payload = balance_payload(theta, state[X_RATE], state[X_P_2], model)
    if not math.isfinite(payload):
        return
    # the running mean restarts with each still period (the payload may have changed while moving)
    w = min(1.0, dt / min(counted, params[E_AVERAGE]))
    state[X_ESTIMATE] = payload if counted <= dt or not math.isfinite(state[X_ESTIMATE]) else state[X_ESTIMATE]
    state[X_ESTIMATE] += w * (payload - state[X_ESTIMATE])
    # a friction band is uniform: sigma = band / sqrt(3); pressure noise after two filter stages
    noise = abs(per_pa) * params[E_PRESSURE_SIGMA] * math.sqrt(a / 2.0)
    # the muscle force's uncertainty acts on all the torque it holds: the arm's own share included
    held = (state[X_ESTIMATE] + model[ix.M_ARM] * model[ix.L_COM] / model[ix.L_ARM]) * params[E_FORCE_SIGMA]
    # and a deficit the balance does not know takes effective pressure below the threshold
    shortfall = max(1.0 - state[X_P_2] * model[ix.INV_P_LOW_THRESHOLD], 0.0)
    deficit = abs(per_pa) * params[E_DEFICIT_SIGMA] * shortfall * shortfall
    sigma = math.sqrt(band * band / 3.0 + noise * noise + params[E_MODEL_SIGMA] ** 2 + held * held + deficit**2)
    state[X_SIGMA] = sigma
    settled = 1.0 - math.exp(-counted / params[E_AVERAGE])
    state[X_CONFIDENCE] = settled / (1.0 + (sigma / SIGMA_REFERENCE_KG) ** 2)


class PayloadEstimator:
    """Python face of the estimator: one per run or per control process, with its own memory."""

    def __init__(self, model: PlantParams | None = None, params: EstimatorParams | None = None) -> None:
        params = params or EstimatorParams()
        self.model = params.balance_model(model or PlantParams())
        self.params = params.pack()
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


CALIBRATION_DEFICITS_PA = np.arange(0.0, 2e5 + 1.0, 2.5e3)  # the deficits calibrate() tries


def calibrate(
    model: PlantParams, holds: Sequence[tuple[float, float, float, float]], base: EstimatorParams | None = None
) -> EstimatorParams:
    """The estimator's parameters fitted to holds at known payloads: holds are (angle [rad], its rate
    [rad/s], gauge pressure [Pa], payload [kg]) of a nearly still arm (means over a second or two).

    The balance's payload is linear in the force scale at a given deficit (payload = s a - b - c, b the
    friction's share), so each deficit of CALIBRATION_DEFICITS_PA gets its least-squares scale in closed
    form and the best pair is kept; model_sigma_kg is the residual's RMS (over holds - 2), what the balance
    misses at a known payload, and it replaces the uncalibrated force_sigma. Holds at several payloads and
    angles (so pressures) are needed to tell the scale from the deficit."""
    base = base or EstimatorParams()
    if len(holds) < 3:
        raise ParameterError("holds", "needs at least three holds at known payloads")
    data = np.asarray(holds, dtype=float)
    if data.ndim != 2 or data.shape[1] != 4 or not np.all(np.isfinite(data)):
        raise ParameterError("holds", "needs finite (angle, rate, pressure, payload) holds")
    if np.any(np.sin(data[:, 0]) < base.min_sin):
        raise ParameterError("holds", f"needs holds at angles with sin(theta) >= {base.min_sin}")
    best: tuple[float, float, float] | None = None
    for deficit in map(float, CALIBRATION_DEFICITS_PA):
        unit = dataclasses.replace(base, force_scale=1.0, low_pressure_deficit_pa=deficit)
        vector = unit.balance_model(model)
        c = vector[ix.M_ARM] * vector[ix.L_COM] / vector[ix.L_ARM]
        lever = vector[ix.GRAVITY] * np.sin(data[:, 0]) * vector[ix.L_ARM]
        b = np.array([friction_torque(omega, vector) for _, omega, _, _ in data]) / lever
        a = np.array([balance_payload(theta, omega, p, vector) for theta, omega, p, _ in data]) + b + c
        target = data[:, 3] + b + c
        scale = float(np.dot(a, target) / np.dot(a, a))
        if not 0.5 <= scale <= 1.5:
            continue
        sq = float(np.sum((scale * a - target) ** 2))
        if best is None or sq < best[2]:
            best = (scale, float(deficit), sq)
    if best is None:
        raise ParameterError("holds", "no force scale in 0.5-1.5 fits these holds")
    scale, deficit, sq = best
    rms = math.sqrt(sq / max(len(holds) - 2, 1))
    return dataclasses.replace(
        base,
        force_scale=scale,
        low_pressure_deficit_pa=float(deficit),
        model_sigma_kg=rms,
        force_sigma=0.0,
        deficit_sigma_pa=0.0,
    )


def calibration_holds(
    plant: PlantParams,
    payloads_kg: Sequence[float],
    angles_deg: Sequence[float],
    *,
    controller: str = "ff+pid",
    hold_s: float = 8.0,
    average_s: float = 2.0,
    dt: float = 1e-3,
    seed: int = 0,
) -> list[tuple[float, float, float, float]]:
    """Holds at known payloads on a simulated rig, as an operator would record them with weights on a
    real one: lift to each angle, hold, and over the hold's end take the measured angle's mean and slope
    and the measured pressure's mean (calibrate()'s holds)."""
    from pamcore.controllers import make_controller
    from pamcore.sim import simulate
    from pamcore.trajectory import lift_hold_return

    out = []
    for angle in angles_deg:
        trajectory = lift_hold_return(hold_deg=float(angle), hold_s=hold_s, return_s=1.0, final_rest_s=0.5)
        phase = trajectory.phase("hold")
        end = int(round(phase.end_s / dt))
        window = slice(end - int(round(average_s / dt)), end)
        for payload in payloads_kg:
            r = simulate(make_controller(controller), trajectory, float(payload), plant=plant, dt=dt, seed=seed)
            theta = r.theta_measured[window]
            rate = float(np.polyfit(np.arange(theta.size) * dt, theta, 1)[0])
            out.append((float(np.mean(theta)), rate, float(np.mean(r.pressure_measured[window])), float(payload)))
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
    from pamcore.closed_loop import sample_reference
    from pamcore.controllers.base import Measurement, Reference
    from pamcore.rig import SimulatedRig

    policy = policy or FeedPolicy()
    estimator = PayloadEstimator(controller.model, params)
    t, theta_d, omega_d, alpha_d = sample_reference(trajectory, dt)
    ticks = t.size
    # the closed-loop tick split where the estimator sits: between the sensors and the controller
    rig = SimulatedRig(plant, theta=trajectory.start_rad, payload_kg=payload_kg, dt=dt, seed=seed)
    out_theta, out_meas = np.empty(ticks), np.empty(ticks)
    estimates, told = np.empty((ticks, 3)), np.empty(ticks)
    told_kg, latched = typed_kg, math.nan
    controller.reset()
    for i in range(ticks):
        out_theta[i] = rig.theta
        sensors = rig.sense()
        theta_m, p_m = sensors.theta, sensors.pressure_gauge
        estimates[i] = estimator.step(theta_m, p_m, dt)
        reference = Reference(theta_d[i], omega_d[i], alpha_d[i])
        if feed:
            before = told_kg
            told_kg, latched = fed_payload(policy, typed_kg, told_kg, latched, tuple(estimates[i]), dt)
            if bumpless:
                handover(controller, reference, Measurement(theta_m, p_m, before), before, told_kg)
        told[i] = told_kg
        command = controller.update(t[i], dt, reference, Measurement(theta_m, p_m, told_kg))
        out_meas[i] = theta_m
        rig.apply(command.u)
    return EstimatedRun(t, theta_d, out_theta, out_meas, estimates, told)
