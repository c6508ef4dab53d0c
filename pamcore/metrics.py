"""Run scores (docs/model.md §8): nu (eq 15), omega with |kappa| (eq 16-17), J over a set (eq 18), and the
engineer's figures: RMS and max error, lag, start delay, overshoot, settling, steady-state error, per phase.

Inputs are angles in rad sampled at a fixed step; figures named *_deg are in degrees. A rig is scored on
what its sensor reads, so offline runs are scored on the measured angle too (with CURVATURE_CUTOFF_HZ);
the true angle of a simulation is a separate figure.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from pamcore.trajectory import Phase

SETTLING_BAND_DEG = 2.0
STEADY_WINDOW_S = 1.0
MAX_LAG_S = 3.0
MIN_LAG_S = -1.0  # an arm ahead of its reference has a negative lag, not a lag of zero
START_RISE_DEG = 1.0
START_BASELINE_S = 0.2
CURVATURE_CUTOFF_HZ = 5.0  # zero-phase low-pass of a measured angle before its curvature
W_NU = 0.25
W_OMEGA = 0.75


@dataclass(frozen=True)
class Scores:
    nu: float  # rad^2 s
    omega: float  # total |curvature| of theta(t), rad in, s
    rms_error_deg: float
    max_error_deg: float
    lag_s: float
    overshoot_deg: float  # above the highest reference angle
    undershoot_deg: float  # below the lowest reference angle
    settling_time_s: float  # from the start until |e| stays within the band; nan if it never does
    steady_state_error_deg: float  # mean error over the last second

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class RunMetrics:
    overall: Scores
    phases: dict[str, Scores]
    start_delay_s: float = math.nan  # from the start of the lift until theta is START_RISE_DEG up

    def as_dict(self) -> dict[str, object]:
        """Overall figures at the top level (lag_s is the lift's, as in the paper), phases nested."""
        out: dict[str, object] = dict(self.overall.as_dict())
        out["start_delay_s"] = self.start_delay_s
        out["phases"] = {name: s.as_dict() for name, s in self.phases.items()}
        return out


def tracking_error_integral(t: np.ndarray, theta_d: np.ndarray, theta: np.ndarray) -> float:
    """nu = integral of (theta_d - theta)^2 dt (eq 15), trapezoid rule."""
    return float(np.trapezoid((theta_d - theta) ** 2, t))


def total_curvature(t: np.ndarray, theta: np.ndarray) -> float:
    """omega = integral of |theta''| / (1 + theta'^2)^(3/2) dt (eq 16-17 with |kappa|)."""
    if theta.size < 3:
        return 0.0
    d1 = np.gradient(theta, t, edge_order=2)
    d2 = np.gradient(d1, t, edge_order=2)
    return float(np.trapezoid(np.abs(d2) / (1.0 + d1**2) ** 1.5, t))


def lag(t: np.ndarray, theta_d: np.ndarray, theta: np.ndarray, start_s: float, end_s: float) -> float:
    """The shift tau in [-1, 3] s that best aligns theta(t) with theta_d(t - tau) over [start, end).

    Negative: the arm is ahead of its reference. The search is clipped where the run has no samples.
    """
    dt = float(t[1] - t[0])
    i0 = int(round(start_s / dt))
    i1 = min(int(round(end_s / dt)), t.size)
    if i1 - i0 < 2:
        return math.nan
    max_shift = min(int(round(MAX_LAG_S / dt)), i0)
    min_shift = -min(int(round(-MIN_LAG_S / dt)), t.size - i1)

    def cost(shift: int) -> float:
        return float(np.mean((theta[i0:i1] - theta_d[i0 - shift : i1 - shift]) ** 2))

    coarse = max(1, int(round(0.01 / dt)))
    best = min(range(min_shift, max_shift + 1, coarse), key=cost)
    fine = range(max(min_shift, best - coarse), min(max_shift, best + coarse) + 1)
    return min(fine, key=cost) * dt


def start_delay(t: np.ndarray, theta: np.ndarray, start_s: float, rise_deg: float = START_RISE_DEG) -> float:
    """Time [s] from start_s until theta first rises rise_deg above its value at start_s (the paper's
    Fig 10 "about 1 s of delay"). The value at start_s is the mean of the START_BASELINE_S before it, so
    that one noisy sensor sample does not set it. nan if theta never rises that far."""
    dt = float(t[1] - t[0])
    i0 = int(round(start_s / dt))
    if not 0 <= i0 < t.size:
        return math.nan
    base = float(np.mean(theta[max(0, i0 - int(round(START_BASELINE_S / dt))) : i0 + 1]))
    above = np.nonzero(theta[i0:] > base + math.radians(rise_deg))[0]
    return float(above[0] * dt) if above.size else math.nan


def _scores(
    t: np.ndarray,
    theta_d: np.ndarray,
    theta: np.ndarray,
    theta_for_curvature: np.ndarray,
    lag_s: float,
    ref_low: float,
    ref_high: float,
) -> Scores:
    error_deg = np.degrees(theta_d - theta)
    outside = np.nonzero(np.abs(error_deg) > SETTLING_BAND_DEG)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == error_deg.size - 1:
        settling = math.nan
    else:
        settling = float(t[outside[-1] + 1] - t[0])
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    window = max(1, int(round(STEADY_WINDOW_S / dt)))
    return Scores(
        nu=tracking_error_integral(t, theta_d, theta),
        omega=total_curvature(t, theta_for_curvature),
        rms_error_deg=float(np.sqrt(np.mean(error_deg**2))),
        max_error_deg=float(np.max(np.abs(error_deg))),
        lag_s=lag_s,
        overshoot_deg=float(max(0.0, np.degrees(np.max(theta) - ref_high))),
        undershoot_deg=float(max(0.0, np.degrees(ref_low - np.min(theta)))),
        settling_time_s=settling,
        steady_state_error_deg=float(np.mean(error_deg[-window:])),
    )


def smooth(theta: np.ndarray, dt: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase low-pass (2nd-order Butterworth, forward and back) of a measured angle.

    The curvature needs theta''; on a quantised, noisy sensor angle that is noise, so a measured run is
    smoothed first (a simulated run is scored on the true angle and needs none).
    """
    if theta.size < 16:
        return theta
    from scipy.signal import butter, filtfilt  # here: scipy.signal costs every importer a second or more

    b, a = butter(2, cutoff_hz, fs=1.0 / dt)
    return filtfilt(b, a, theta)


def score(
    t: np.ndarray,
    theta_d: np.ndarray,
    theta: np.ndarray,
    phases: tuple[Phase, ...] = (),
    curvature_cutoff_hz: float | None = None,
) -> RunMetrics:
    """Scores of one run over its whole length and over each phase.

    The overall lag is the lift phase's where there is one (over a whole run the slow return would
    dominate), else the whole run's. With curvature_cutoff_hz, omega is computed on the smoothed angle.
    """
    if curvature_cutoff_hz is not None:
        return _score(t, theta_d, theta, smooth(theta, float(t[1] - t[0]), curvature_cutoff_hz), phases)
    return _score(t, theta_d, theta, theta, phases)


def _score(
    t: np.ndarray, theta_d: np.ndarray, theta: np.ndarray, theta_for_curvature: np.ndarray, phases: tuple[Phase, ...]
) -> RunMetrics:
    ref_low, ref_high = float(np.min(theta_d)), float(np.max(theta_d))
    dt = float(t[1] - t[0])
    per_phase: dict[str, Scores] = {}
    for ph in phases:
        i0, i1 = int(round(ph.start_s / dt)), min(int(round(ph.end_s / dt)), t.size)
        if i1 - i0 < 3:
            continue
        ph_lag = lag(t, theta_d, theta, ph.start_s, ph.end_s)
        per_phase[ph.name] = _scores(
            t[i0:i1], theta_d[i0:i1], theta[i0:i1], theta_for_curvature[i0:i1], ph_lag, ref_low, ref_high
        )
    overall_lag = per_phase["lift"].lag_s if "lift" in per_phase else lag(t, theta_d, theta, 0.0, float(t[-1]))
    lift = [ph for ph in phases if ph.name == "lift"]
    delay = start_delay(t, theta, lift[0].start_s) if lift else math.nan
    overall = _scores(t, theta_d, theta, theta_for_curvature, overall_lag, ref_low, ref_high)
    return RunMetrics(overall, per_phase, delay)


def combined_score(nu: np.ndarray, omega: np.ndarray, w_nu: float = W_NU, w_omega: float = W_OMEGA) -> np.ndarray:
    """J of eq 18 over a set of runs: each metric normalised by its minimum over the set."""
    nu = np.asarray(nu, dtype=float)
    omega = np.asarray(omega, dtype=float)
    if np.min(nu) <= 0 or np.min(omega) <= 0:
        raise ValueError("J is undefined when a run has nu or omega of zero (it never left the dead band)")
    return w_nu * nu / np.min(nu) + w_omega * omega / np.min(omega)


@dataclass(frozen=True)
class BatchScores:
    nu: np.ndarray
    omega: np.ndarray
    rms_error_deg: np.ndarray
    max_error_deg: np.ndarray
    phase_rms_error_deg: dict[str, np.ndarray]


def score_batch(
    t: np.ndarray,
    theta_d: np.ndarray,
    theta: np.ndarray,
    phases: tuple[Phase, ...] = (),
    curvature_cutoff_hz: float | None = None,
) -> BatchScores:
    """nu, omega, RMS and max error of each row of theta (runs x ticks), vectorised; with
    curvature_cutoff_hz, omega of each row is computed on the smoothed angle, as score() does."""
    error = theta_d[None, :] - theta
    curved = theta
    if curvature_cutoff_hz is not None and theta.shape[1] >= 16:
        from scipy.signal import butter, filtfilt

        b, a = butter(2, curvature_cutoff_hz, fs=1.0 / float(t[1] - t[0]))
        curved = filtfilt(b, a, theta, axis=1)
    d1 = np.gradient(curved, t, axis=1, edge_order=2)
    d2 = np.gradient(d1, t, axis=1, edge_order=2)
    dt = float(t[1] - t[0])
    phase_rms = {}
    for ph in phases:
        i0, i1 = int(round(ph.start_s / dt)), min(int(round(ph.end_s / dt)), t.size)
        phase_rms[ph.name] = np.degrees(np.sqrt(np.mean(error[:, i0:i1] ** 2, axis=1)))
    return BatchScores(
        nu=np.trapezoid(error**2, t, axis=1),
        omega=np.trapezoid(np.abs(d2) / (1.0 + d1**2) ** 1.5, t, axis=1),
        rms_error_deg=np.degrees(np.sqrt(np.mean(error**2, axis=1))),
        max_error_deg=np.degrees(np.max(np.abs(error), axis=1)),
        phase_rms_error_deg=phase_rms,
    )
