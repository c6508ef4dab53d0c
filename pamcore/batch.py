"""Scored batches for tuning: many closed-loop runs, each reduced to its scores inside the compiled kernel.

A tuning job needs nu, omega, RMS and max error of each run, not its signals. Keeping only the measured
angle of one run at a time (and scoring it there) means no (runs x ticks) arrays, so a batch of any size
costs memory for one run per thread. Each run may have its own gains, payload and plant (a Monte Carlo
draw of the plant); all share the trajectory, the controller's model and one sensor-noise realisation
(common random numbers), exactly as pamcore.sim.simulate_batch does; each tick is pamcore.closed_loop's.

The scores equal pamcore.metrics.score_batch on the measured angle with CURVATURE_CUTOFF_HZ to round-off:
the zero-phase low-pass is scipy's filtfilt (odd padding of 3 (order + 1) samples, steady-state initial
conditions) written out, and the derivatives are numpy's second-order gradient.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from pamcore import closed_loop as cl
from pamcore.closed_loop import initial_state
from pamcore.closed_loop import noise_for as noise_for  # its earlier home, kept importable
from pamcore.controllers import kernel as k
from pamcore.metrics import CURVATURE_CUTOFF_HZ
from pamcore.plant import PlantParams
from pamcore.sensing import delay_steps, sensor_vector
from pamcore.trajectory import Trajectory

FILTER_PAD = 9  # scipy's filtfilt default padlen for a 2nd-order filter: 3 * max(len(a), len(b))
# columns of the score matrix
NU, OMEGA, RMS_DEG, MAX_DEG = range(4)
SCORE_NAMES = ("nu", "omega", "rms_error_deg", "max_error_deg")


@njit(cache=True, error_model="numpy")
def measured_angle(
    plant: np.ndarray,
    model: np.ndarray,
    kind: int,
    gains: np.ndarray,
    theta_d: np.ndarray,
    omega_d: np.ndarray,
    alpha_d: np.ndarray,
    payload_kg: float,
    model_payload_kg: float,
    noise: np.ndarray,
    sensors: np.ndarray,
    delay_ticks: int,
    dt: float,
    x0: np.ndarray,
    out: np.ndarray,
) -> None:
    """One run at a constant payload; writes the measured angle of each tick into out (pamcore.closed_loop's
    tick, as pamcore.sim._run takes it, without the channels a score does not read)."""
    state = np.zeros(k.S_SIZE)
    terms = np.zeros(k.T_SIZE)
    queue = cl.delay_line(delay_ticks)
    x = x0.copy()
    for i in range(theta_d.shape[0]):
        theta_m, _, _ = cl.tick(
            x,
            queue,
            i,
            noise[i, cl.NOISE_ANGLE],
            noise[i, cl.NOISE_PRESSURE],
            payload_kg,
            plant,
            sensors,
            kind,
            gains,
            state,
            model,
            theta_d[i],
            omega_d[i],
            alpha_d[i],
            model_payload_kg,
            terms,
            dt,
        )
        out[i] = theta_m


@njit(cache=True, error_model="numpy")
def _lfilter(b: np.ndarray, a: np.ndarray, x: np.ndarray, y: np.ndarray, z0: float, z1: float, step: int) -> None:
    """2nd-order direct form II transposed (a[0] = 1) over x into y, forward (step 1) or backward (-1)."""
    n = x.shape[0]
    i = 0 if step > 0 else n - 1
    for _ in range(n):
        xi = x[i]
        yi = b[0] * xi + z0
        z0 = b[1] * xi + z1 - a[1] * yi
        z1 = b[2] * xi - a[2] * yi
        y[i] = yi
        i += step


@njit(cache=True, error_model="numpy")
def filtfilt2(b: np.ndarray, a: np.ndarray, zi: np.ndarray, x: np.ndarray, ext: np.ndarray) -> np.ndarray:
    """scipy.signal.filtfilt(b, a, x) for a 2nd-order filter (padtype odd, padlen 9); ext is scratch of
    len(x) + 18. Returns a view of ext holding the filtered signal."""
    n = x.shape[0]
    pad = FILTER_PAD
    for j in range(pad):
        ext[j] = 2.0 * x[0] - x[pad - j]
        ext[pad + n + j] = 2.0 * x[n - 1] - x[n - 2 - j]
    ext[pad : pad + n] = x
    _lfilter(b, a, ext, ext, zi[0] * ext[0], zi[1] * ext[0], 1)
    last = ext[ext.shape[0] - 1]
    _lfilter(b, a, ext, ext, zi[0] * last, zi[1] * last, -1)
    return ext[pad : pad + n]


@njit(cache=True, error_model="numpy")
def _gradient(f: np.ndarray, dt: float, out: np.ndarray) -> None:
    """numpy.gradient(f, dt, edge_order=2) at a uniform step."""
    n = f.shape[0]
    for i in range(1, n - 1):
        out[i] = (f[i + 1] - f[i - 1]) / (2.0 * dt)
    out[0] = (-3.0 * f[0] + 4.0 * f[1] - f[2]) / (2.0 * dt)
    out[n - 1] = (3.0 * f[n - 1] - 4.0 * f[n - 2] + f[n - 3]) / (2.0 * dt)


@njit(cache=True, error_model="numpy")
def score_measured(
    theta_d: np.ndarray,
    theta_m: np.ndarray,
    dt: float,
    b: np.ndarray,
    a: np.ndarray,
    zi: np.ndarray,
    ext: np.ndarray,
    d1: np.ndarray,
    d2: np.ndarray,
    out: np.ndarray,
) -> None:
    """nu, omega (on the low-passed angle), RMS and max error [deg] of one run into out[0:4]."""
    n = theta_d.shape[0]
    sq_sum = 0.0
    trap = 0.0
    worst = 0.0
    previous = 0.0
    for i in range(n):
        e = theta_d[i] - theta_m[i]
        sq = e * e
        sq_sum += sq
        if i > 0:
            trap += 0.5 * (sq + previous)
        previous = sq
        worst = max(worst, abs(e))
    smooth = filtfilt2(b, a, zi, theta_m, ext)
    _gradient(smooth, dt, d1)
    _gradient(d1, dt, d2)
    curvature = 0.0
    previous = 0.0
    for i in range(n):
        stretch = 1.0 + d1[i] * d1[i]
        c = abs(d2[i]) / (stretch * math.sqrt(stretch))  # stretch ** 1.5 without a pow
        if i > 0:
            curvature += 0.5 * (c + previous)
        previous = c
    out[NU] = trap * dt
    out[OMEGA] = curvature * dt
    out[RMS_DEG] = np.degrees(np.sqrt(sq_sum / n))
    out[MAX_DEG] = np.degrees(worst)


# nogil: a thread that runs a batch leaves the rest of its process running
@njit(cache=True, parallel=True, nogil=True, error_model="numpy")
def _scored_batch(
    plant_rows: np.ndarray,
    sensor_rows: np.ndarray,
    delay_rows: np.ndarray,
    x0_rows: np.ndarray,
    model: np.ndarray,
    kind: int,
    gain_rows: np.ndarray,
    plant_index: np.ndarray,
    payload: np.ndarray,
    model_payload: np.ndarray,
    theta_d: np.ndarray,
    omega_d: np.ndarray,
    alpha_d: np.ndarray,
    noise: np.ndarray,
    dt: float,
    b: np.ndarray,
    a: np.ndarray,
    zi: np.ndarray,
    out: np.ndarray,
) -> None:
    n = theta_d.shape[0]
    for r in prange(gain_rows.shape[0]):
        j = plant_index[r]
        theta_m = np.empty(n)
        ext = np.empty(n + 2 * FILTER_PAD)
        d1 = np.empty(n)
        d2 = np.empty(n)
        measured_angle(
            plant_rows[j],
            model,
            kind,
            gain_rows[r],
            theta_d,
            omega_d,
            alpha_d,
            payload[r],
            model_payload[r],
            noise,
            sensor_rows[j],
            delay_rows[j],
            dt,
            x0_rows[r],
            theta_m,
        )
        score_measured(theta_d, theta_m, dt, b, a, zi, ext, d1, d2, out[r])


@dataclass(frozen=True)
class RunScores:
    """Scores of each run of a batch, on the measured angle (arrays of length runs)."""

    nu: np.ndarray
    omega: np.ndarray
    rms_error_deg: np.ndarray
    max_error_deg: np.ndarray

    @staticmethod
    def from_matrix(m: np.ndarray) -> RunScores:
        return RunScores(m[:, NU].copy(), m[:, OMEGA].copy(), m[:, RMS_DEG].copy(), m[:, MAX_DEG].copy())


def score_runs(
    kind: int,
    model_vector: np.ndarray,
    gain_rows: np.ndarray,
    plants: Sequence[PlantParams],
    plant_index: np.ndarray,
    payloads_kg: np.ndarray,
    trajectory: Trajectory,
    *,
    model_payloads_kg: np.ndarray | None = None,
    dt: float = 1e-3,
    seed: int = 0,
    cutoff_hz: float = CURVATURE_CUTOFF_HZ,
) -> np.ndarray:
    """Run r: gains gain_rows[r] on plants[plant_index[r]] at payloads_kg[r] (the feedforward told
    model_payloads_kg[r], default the true payload); returns the (runs, 4) score matrix (SCORE_NAMES)."""
    gain_rows = np.ascontiguousarray(gain_rows, dtype=float)
    plant_index = np.ascontiguousarray(plant_index, dtype=np.int64)
    payloads = np.ascontiguousarray(payloads_kg, dtype=float)
    told = payloads if model_payloads_kg is None else np.ascontiguousarray(model_payloads_kg, dtype=float)
    runs = gain_rows.shape[0]
    if not (plant_index.shape == payloads.shape == told.shape == (runs,)):
        raise ValueError("gain_rows, plant_index and payloads need one entry per run")
    if runs and (plant_index.min() < 0 or plant_index.max() >= len(plants)):
        raise ValueError("plant_index out of range")
    t, theta_d, omega_d, alpha_d = cl.sample_reference(trajectory, dt)
    ticks = t.size
    plant_rows = np.stack([p.pack() for p in plants])
    sensor_rows = np.stack([sensor_vector(p) for p in plants])
    delay_rows = np.array([delay_steps(p, dt) for p in plants], dtype=np.int64)
    x0_cache: dict[tuple[int, float], np.ndarray] = {}
    x0_rows = np.empty((runs, cl.X_SIZE))
    for r in range(runs):
        key = (int(plant_index[r]), float(payloads[r]))
        if key not in x0_cache:
            x0_cache[key] = initial_state(plants[key[0]], trajectory.start_rad, key[1])
        x0_rows[r] = x0_cache[key]
    from scipy.signal import butter, lfilter_zi  # here: scipy.signal costs every importer a second or more

    b, a = butter(2, cutoff_hz, fs=1.0 / dt)
    zi = lfilter_zi(b, a)
    out = np.empty((runs, len(SCORE_NAMES)))
    if runs:
        _scored_batch(
            plant_rows,
            sensor_rows,
            delay_rows,
            x0_rows,
            np.ascontiguousarray(model_vector, dtype=float),
            int(kind),
            gain_rows,
            plant_index,
            payloads,
            told,
            theta_d,
            omega_d,
            alpha_d,
            noise_for(seed, ticks),
            dt,
            np.ascontiguousarray(b),
            np.ascontiguousarray(a),
            np.ascontiguousarray(zi),
            out,
        )
    return out
