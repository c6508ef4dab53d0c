"""Robustness of a controller over drawn plants (issue 23): each plant the base one with its friction,
damping, muscle force, inertia and valve flow each scaled by a factor drawn uniform in 1 +- spread, every
run scored (RMS on the measured angle, as a run is) and checked against the supervisor's limits on its
signals (app/control/proc/supervisor.py: the angle's change over its window, the following error held for
its time, the angle's and the pressure's range, finite readings).

The tuning service's robust study (pamcore/perturb.py) draws the force, friction (b and tau_c together),
inertia and low-pressure deficit; this one draws the five the issue names, damping apart from friction and
the valve's flow (its orifice area), relative to whatever the base plant has.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from pamcore.controllers.base import Controller
from pamcore.metrics import CURVATURE_CUTOFF_HZ, score
from pamcore.plant import PlantParams
from pamcore.sim import simulate
from pamcore.trajectory import Trajectory

# the factors of a draw, in the order of its columns
FACTORS = ("friction", "damping", "force", "inertia", "valve_flow")


@dataclass(frozen=True, kw_only=True)
class TripLimits:
    """The supervisor's limits (app/control/shared/safety.py Limits, whose defaults these are)."""

    max_speed_deg_s: float = 90.0
    speed_window_s: float = 0.05
    following_error_deg: float = 40.0
    following_error_s: float = 2.0
    angle_min_deg: float = -3.0
    angle_max_deg: float = 108.0
    pressure_min_pa: float = -30e3
    pressure_max_pa: float = 0.9e6


def draw_factors(count: int, seed: int, spread: float = 0.2) -> np.ndarray:
    """(count, len(FACTORS)) factors uniform in [1 - spread, 1 + spread]; draw i depends on (seed, i) alone."""
    if not (math.isfinite(spread) and 0.0 <= spread < 1.0):
        raise ValueError(f"spread must be in [0, 1), got {spread}")
    rows = [np.random.default_rng([seed, i]).random(len(FACTORS)) for i in range(count)]
    return 1.0 - spread + 2.0 * spread * np.array(rows).reshape(count, len(FACTORS))


def drawn_plant(base: PlantParams, factors: Sequence[float]) -> PlantParams:
    friction, damping, force, inertia, flow = (float(f) for f in factors)
    arm = dataclasses.replace(
        base.arm, coulomb_nm=base.arm.coulomb_nm * friction, viscous_nms=base.arm.viscous_nms * damping
    )
    valve = dataclasses.replace(base.valve, max_area_m2=base.valve.max_area_m2 * flow)
    return dataclasses.replace(
        base,
        arm=arm,
        valve=valve,
        muscle_force_scale=base.muscle_force_scale * force,
        inertia_scale=base.inertia_scale * inertia,
    )


def trips(
    t: np.ndarray, theta_d: np.ndarray, theta_m: np.ndarray, pressure_m: np.ndarray, limits: TripLimits
) -> list[str]:
    """The supervisor limits a run's measured signals cross (empty: none)."""
    out: list[str] = []
    if not (np.all(np.isfinite(theta_m)) and np.all(np.isfinite(pressure_m))):
        return ["non-finite reading"]
    dt = float(t[1] - t[0])
    n = max(1, int(round(limits.speed_window_s / dt)))
    if (
        len(theta_m) > n
        and math.degrees(float(np.max(np.abs(theta_m[n:] - theta_m[:-n])))) / (n * dt) > limits.max_speed_deg_s
    ):
        out.append("over-speed")
    over = np.abs(theta_d - theta_m) > math.radians(limits.following_error_deg)
    if _longest_run(over) * dt > limits.following_error_s:
        out.append("following error")
    angle = np.degrees(theta_m)
    if np.any(angle < limits.angle_min_deg) or np.any(angle > limits.angle_max_deg):
        out.append("angle range")
    if np.any(pressure_m < limits.pressure_min_pa) or np.any(pressure_m > limits.pressure_max_pa):
        out.append("pressure range")
    return out


def _longest_run(flags: np.ndarray) -> int:
    if not np.any(flags):
        return 0
    edges = np.diff(np.concatenate(([0], flags.astype(np.int8), [0])))
    return int(np.max(np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)))


@dataclass(frozen=True)
class RobustRun:
    plant_index: int
    payload_kg: float
    rms_error_deg: float
    peak_speed_deg_s: float  # the arm's own (true angle), over the supervisor's window
    tripped: tuple[str, ...]


def study(
    make: Callable[[], Controller],
    plants: Sequence[PlantParams],
    payloads_kg: Sequence[float],
    trajectory: Trajectory,
    *,
    limits: TripLimits | None = None,
    seed: int = 0,
    workers: int = 1,
) -> list[RobustRun]:
    """Every plant at every payload (plant-major), on one noise realisation per run (seed + run index).
    The compiled simulation lets go of the GIL, so workers are threads."""
    limits = limits or TripLimits()
    jobs = [(i, float(m)) for i in range(len(plants)) for m in payloads_kg]

    def one(k: int) -> RobustRun:
        i, m = jobs[k]
        r = simulate(make(), trajectory, m, plant=plants[i], seed=seed + k)
        rms = score(
            r.t, r.theta_desired, r.theta_measured, trajectory.phases, CURVATURE_CUTOFF_HZ
        ).overall.rms_error_deg
        n = max(1, int(round(limits.speed_window_s / r.dt)))
        speed = math.degrees(float(np.max(np.abs(r.theta[n:] - r.theta[:-n])))) / (n * r.dt)
        crossed = trips(r.t, r.theta_desired, r.theta_measured, r.pressure_measured, limits)
        return RobustRun(i, m, float(rms), speed, tuple(crossed))

    if workers <= 1:
        return [one(k) for k in range(len(jobs))]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, range(len(jobs))))
