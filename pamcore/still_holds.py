"""Still holds found in a recorded run: the stretches where the measured angle stayed put with one payload
on the arm, as the payload estimator's calibration takes them (pamcore.payload_estimate.calibrate).

A lab calibrates the estimate of a real rig on holds at known payloads; it need not hold them by hand for
the purpose: every lift-hold-return it ran with known weights on the arm has one. A stretch counts once the
arm has been still for `settle_s` (the muscles' pressure has settled too), and its last `average_s` give
the hold: the angle's mean and slope and the gauge pressure's mean, as in calibration_holds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pamcore.params import bounded, check_bounds

Hold = tuple[float, float, float, float]  # angle [rad], its rate [rad/s], gauge pressure [Pa], payload [kg]


@dataclass(frozen=True, kw_only=True)
class StillnessParams:
    """What counts as still. The rate is taken between the means of two adjacent `smoothing_s` windows, so
    that sensor noise (0.1 degree RMS on paper-sim) does not read as motion."""

    average_s: float = bounded(2.0, "s", 0.2, 60.0, "the end of a hold the figures are averaged over")
    settle_s: float = bounded(2.0, "s", 0.0, 60.0, "how long the arm must be still before that")
    smoothing_s: float = bounded(0.25, "s", 0.01, 5.0, "the windows the rate is taken between")
    # an integrator still winding the arm onto its set point creeps at a few tenths of a degree a second
    # (0.8 deg/s at 80 deg, 0 kg under ff+pid), and calibrate() takes the creep's rate with each hold
    max_rate_rad_s: float = bounded(math.radians(1.0), "rad/s", 1e-5, 1.0, "fastest drift that is still")
    max_payload_change_kg: float = bounded(0.01, "kg", 0.0, 10.0, "payload range within a hold")

    def __post_init__(self) -> None:
        check_bounds(self)


def still_holds(
    t: np.ndarray,
    theta: np.ndarray,
    pressure: np.ndarray,
    payload_kg: np.ndarray,
    params: StillnessParams | None = None,
) -> list[Hold]:
    """The holds of one uniformly sampled run (SI, gauge pressure), oldest first; none if it never held."""
    p = params or StillnessParams()
    t, theta, pressure, payload_kg = (np.asarray(a, dtype=float) for a in (t, theta, pressure, payload_kg))
    n = t.size
    if n < 3:
        return []
    dt = float(np.median(np.diff(t)))
    m = max(1, int(round(p.smoothing_s / dt)))
    if n < 2 * m:
        return []
    # mean of theta over [i - m + 1, i] for each i >= m - 1, then the rate between consecutive windows
    cumulative = np.concatenate(([0.0], np.cumsum(theta)))
    means = (cumulative[m:] - cumulative[:-m]) / m
    rate = np.full(n, np.inf)
    rate[2 * m - 1 :] = (means[m:] - means[:-m]) / (m * dt)
    # a sample is still if the rate over the 2m samples ending at it is small: mark the whole window
    slow = np.abs(rate) <= p.max_rate_rad_s
    # sample i is in some slow window iff a slow end lies in [i, i + 2m - 1]
    ends = np.concatenate(([0], np.cumsum(slow)))
    last = np.minimum(np.arange(n) + 2 * m, n)
    still = ends[last] - ends[np.arange(n)] > 0
    out: list[Hold] = []
    need_settle = int(round(p.settle_s / dt))
    need_average = int(round(p.average_s / dt))
    # a payload put on or taken off ends a hold and starts another
    changed = np.abs(np.diff(payload_kg, prepend=payload_kg[0])) > p.max_payload_change_kg
    for start, stop in _stretches(np.where(still, np.cumsum(changed), -1)):
        # a motion shows in the pressure (the valve opens) before the angle's windows see it: the last
        # window of a stretch may hold its onset
        stop -= 2 * m
        if stop - start < need_settle + need_average:
            continue
        window = slice(stop - need_average, stop)
        angles, payloads = theta[window], payload_kg[window]
        if np.ptp(payloads) > p.max_payload_change_kg:
            continue
        slope = float(np.polyfit(t[window] - t[window][0], angles, 1)[0])
        if abs(slope) > p.max_rate_rad_s:
            continue
        out.append((float(np.mean(angles)), slope, float(np.mean(pressure[window])), float(np.mean(payloads))))
    return out


def _stretches(keys: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of one key, keys of -1 (not still) left out."""
    bounds = np.flatnonzero(np.diff(keys)) + 1
    starts = np.concatenate(([0], bounds))
    stops = np.concatenate((bounds, [keys.size]))
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True) if keys[a] >= 0]
