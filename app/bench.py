"""Simulation speed, measured side by side in one run (the figures `pamlab bench` prints).

- single_run_ms: one 25-s closed-loop lift-hold-return (ff+fuzzy, 23 kg) at 1 ms, median of repeats.
- batch_400_s: 400 fuzzy gain sets x 25 s in one batched call (all cores).
- kernel_runs_per_s / job_runs_per_s: 25-s fuzzy runs per second of the scored batch kernel alone and of a
  tuning grid job around it, in this process (app.tuning.bench).
- solve_ivp_ratio: a 25-s open-loop valve profile integrated by scipy's solve_ivp (RK45, rtol 1e-6) over
  pamcore's compiled RK4 at 1 ms on the same equations and the same profile.
"""

from __future__ import annotations

import os
import statistics
import time
from typing import Any

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from pamcore.controllers import make_controller
from pamcore.controllers.gains import FuzzyGains
from pamcore.plant import Plant, PlantState, default_plant, rk4_step
from pamcore.sim import initial_state, simulate, simulate_batch
from pamcore.trajectory import lift_hold_return

PROFILE_SEGMENT_S = 0.5


def open_loop_profile(duration_s: float = 25.0, seed: int = 3) -> np.ndarray:
    """Valve voltages held for 0.5 s each: fill and vent pulses that keep the arm inside its range."""
    rng = np.random.default_rng(seed)
    pattern = np.array([0.4, 0.0, -1.0, 0.3, 0.0, -0.9, 0.5, -0.8, 0.0, -0.6])
    n = int(round(duration_s / PROFILE_SEGMENT_S))
    return np.array([pattern[k % pattern.size] + 0.05 * rng.standard_normal() for k in range(n)])


@njit(cache=True)
def integrate_profile_rk4(
    x0: np.ndarray, volts: np.ndarray, segment_steps: int, dt: float, payload_kg: float, p: np.ndarray
) -> np.ndarray:
    """Angle after each 1-ms step of the profile (RK4, command held per segment)."""
    n = volts.size * segment_steps
    theta = np.empty(n + 1)
    th, om, pr = x0[0], x0[1], x0[2]
    theta[0] = th
    for i in range(n):
        th, om, pr = rk4_step(th, om, pr, volts[i // segment_steps], payload_kg, dt, p)
        theta[i + 1] = th
    return theta


def integrate_profile_scipy(
    x0: np.ndarray,
    volts: np.ndarray,
    payload_kg: float,
    rtol: float,
    atol: np.ndarray,
    plant: Plant,
    sample_dt: float = 1e-3,
) -> np.ndarray:
    """The same profile with solve_ivp, restarted at each segment so the held command is exact."""
    state = np.asarray(x0[:3], dtype=float)  # theta, omega, pressure (a plant state may carry memory after)
    samples = [np.array([state[0]])]
    per_segment = int(round(PROFILE_SEGMENT_S / sample_dt))
    for u in volts:

        def rhs(_t: float, y: np.ndarray, u: float = float(u)) -> tuple[float, float, float]:
            return plant.derivative(PlantState(y[0], y[1], y[2]), u, payload_kg)

        t_eval = np.arange(1, per_segment + 1) * sample_dt
        sol = solve_ivp(rhs, (0.0, PROFILE_SEGMENT_S), state, t_eval=t_eval, rtol=rtol, atol=atol, method="RK45")
        samples.append(sol.y[0])
        state = sol.y[:, -1]
    return np.concatenate(samples)


def _timed(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def run_benchmarks(batch_runs: int = 400, tuning_runs: int = 100) -> dict[str, Any]:
    from app.tuning.bench import tuning_figures

    trajectory = lift_hold_return()
    controller = make_controller("ff+fuzzy")
    simulate(controller, trajectory, 23.0)  # compile (or load the cache) outside the timing
    single_s = _timed(lambda: simulate(controller, trajectory, 23.0), repeats=7)

    side = int(np.ceil(np.sqrt(batch_runs)))
    grid = [
        FuzzyGains(g1=float(a), g2=0.6, h=float(b))
        for a in np.linspace(0.15, 1.2, side)
        for b in np.linspace(0.25, 1.5, side)
    ][:batch_runs]
    fuzzy = make_controller("fuzzy")
    simulate_batch(fuzzy, grid[:2], [23.0], trajectory)
    batch_s = _timed(lambda: simulate_batch(fuzzy, grid, [23.0], trajectory), repeats=1)

    plant_params = default_plant()
    plant = Plant(plant_params)
    x0 = initial_state(plant_params, np.radians(20.0), 11.0)
    volts = open_loop_profile()
    steps = int(round(PROFILE_SEGMENT_S / 1e-3))
    integrate_profile_rk4(x0, volts, steps, 1e-3, 11.0, plant.packed)
    rk4_s = _timed(lambda: integrate_profile_rk4(x0, volts, steps, 1e-3, 11.0, plant.packed), repeats=5)
    atol = np.array([1e-7, 1e-6, 1.0])
    ivp_s = _timed(lambda: integrate_profile_scipy(x0, volts, 11.0, 1e-6, atol, plant), repeats=1)
    return {
        "cores": os.cpu_count(),
        "single_run_ms": single_s * 1e3,
        "single_run_realtime_factor": trajectory.duration_s / single_s,
        "batch_runs": len(grid),
        "batch_400_s": batch_s * 400 / len(grid),
        "batch_per_run_ms": batch_s / len(grid) * 1e3,
        "open_loop_rk4_ms": rk4_s * 1e3,
        "open_loop_solve_ivp_ms": ivp_s * 1e3,
        "solve_ivp_ratio": ivp_s / rk4_s,
        **tuning_figures(tuning_runs),
    }
