"""Recorded runs and their open-loop replay: how a plant is scored against what the arm did
(docs/identification.md §2, "Simulation error")."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pamcore.closed_loop import plant_state
from pamcore.params import ParameterError
from pamcore.plant import PlantParams
from pamcore.replay import replay

NUISANCE_ANGLE_RAD = math.radians(5.0)  # initial angle fitted within this of the first samples' mean
NUISANCE_PRESSURE_PA = 100e3  # initial pressure fitted within this of the first samples' mean
NUISANCE_RATE_RAD_S = math.radians(20.0)  # initial joint speed fitted within this of rest
NUISANCE = 3  # per run: initial angle, speed and pressure
FIRST_SAMPLES = 20
MIN_SAMPLES = 100
DIFF_STEP = 1e-6  # forward-difference step, in units of each parameter's range


@dataclass(frozen=True)
class RecordedRun:
    """One recorded run: uniformly sampled, SI, pressures gauge, angle and pressure as measured."""

    t: np.ndarray  # s
    u: np.ndarray  # V, the command sent at each tick
    theta: np.ndarray  # rad, measured
    pressure: np.ndarray  # Pa gauge, measured
    payload_kg: np.ndarray  # the payload on the arm as recorded
    name: str = "run"

    def __post_init__(self) -> None:
        arrays = {}
        for key in ("t", "u", "theta", "pressure", "payload_kg"):
            value = np.asarray(getattr(self, key), dtype=float)
            if value.ndim != 1:
                raise ParameterError(f"{self.name}.{key}", "must be one-dimensional")
            if not np.all(np.isfinite(value)):
                raise ParameterError(f"{self.name}.{key}", "must be finite (no NaN or inf samples)")
            arrays[key] = value
            object.__setattr__(self, key, value)
        n = arrays["t"].size
        if n < MIN_SAMPLES:
            raise ParameterError(f"{self.name}.t", f"has {n} samples; identification needs at least {MIN_SAMPLES}")
        for key, value in arrays.items():
            if value.size != n:
                raise ParameterError(f"{self.name}.{key}", f"has {value.size} samples, t has {n}")
        steps = np.diff(arrays["t"])
        dt = float(np.median(steps))
        if dt <= 0.0 or np.max(np.abs(steps - dt)) > 1e-6 * max(dt, 1e-9) + 1e-9:
            raise ParameterError(f"{self.name}.t", "must rise in equal steps (one sample per control tick)")
        if np.any(arrays["payload_kg"] < 0.0):
            raise ParameterError(f"{self.name}.payload_kg", "must be >= 0")

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))


def first_state(run: RecordedRun, z0: np.ndarray | None = None, p_atm: float = 101_325.0) -> np.ndarray:
    """(theta, omega, absolute pressure) at the run's first tick: its first samples' mean angle and
    pressure, at rest, moved by the nuisance offsets z0 (angle, speed, pressure in units of NUISANCE_*):
    a run starts where the arm was, not always at rest (after a positioning ramp, or an arm settling)."""
    za, zw, zp = (0.0, 0.0, 0.0) if z0 is None else (float(z0[0]), float(z0[1]), float(z0[2]))
    theta0 = float(np.mean(run.theta[:FIRST_SAMPLES])) + za * NUISANCE_ANGLE_RAD
    p0 = float(np.mean(run.pressure[:FIRST_SAMPLES])) + zp * NUISANCE_PRESSURE_PA
    return plant_state(theta0, zw * NUISANCE_RATE_RAD_S, p0 + p_atm)


def replay_run(
    plant: PlantParams, packed: np.ndarray, run: RecordedRun, z0: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The run's recorded command through plant: (true angle [rad], gauge pressure [Pa]) at each tick."""
    theta = np.empty(run.t.size)
    pressure = np.empty(run.t.size)
    x0 = first_state(run, z0, plant.valve.atmosphere_pa)
    replay(packed, run.u, run.payload_kg, x0, plant.valve_delay_s / run.dt, run.dt, theta, pressure)
    return theta, pressure


def nuisance_bounds(count: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full(NUISANCE * count, -1.0), np.full(NUISANCE * count, 1.0)


def fit_initial_states(plant: PlantParams, runs: Sequence[RecordedRun]) -> list[np.ndarray]:
    """Each run's initial (angle, speed, pressure) offsets that fit plant best, the plant held fixed: how a
    held-out run is started, so that the model (not its first samples' noise) is what is scored."""
    # here: scipy.optimize costs its importer seconds, and a run's replay or its columns need none of it
    from scipy.optimize import least_squares

    out = []
    packed = plant.pack()
    sigma_a, sigma_p = sigmas(plant)
    for run in runs:

        def residual(z: np.ndarray, run: RecordedRun = run) -> np.ndarray:
            theta, pressure = replay_run(plant, packed, run, z)
            r = np.concatenate(((theta - run.theta) / sigma_a, (pressure - run.pressure) / sigma_p))
            return np.where(np.isfinite(r), r, 1e6)

        lo, hi = nuisance_bounds(1)
        result = least_squares(residual, np.zeros(NUISANCE), bounds=(lo, hi), diff_step=DIFF_STEP, max_nfev=30)
        out.append(result.x)
    return out


def sigmas(plant: PlantParams) -> tuple[float, float]:
    """Sensor noise of the base as the residuals' initial weights: angle noise with quantisation, pressure."""
    angle = math.hypot(math.radians(plant.angle_noise_deg), math.radians(plant.angle_quantum_deg) / math.sqrt(12.0))
    return max(angle, math.radians(0.01)), max(plant.pressure_noise_pa, 100.0)


def rms_errors(
    plant: PlantParams, runs: Sequence[RecordedRun], initial: Sequence[np.ndarray] | None = None
) -> tuple[float, float]:
    """(angle RMS [deg], pressure RMS [kPa]) of plant's replay against the runs' measurements, pooled."""
    initial = initial if initial is not None else fit_initial_states(plant, runs)
    packed = plant.pack()
    da, dp = [], []
    for run, z0 in zip(runs, initial, strict=True):
        theta, pressure = replay_run(plant, packed, run, z0)
        da.append(theta - run.theta)
        dp.append(pressure - run.pressure)
    a, p = np.concatenate(da), np.concatenate(dp)
    return math.degrees(float(np.sqrt(np.mean(a * a)))), float(np.sqrt(np.mean(p * p))) / 1e3
