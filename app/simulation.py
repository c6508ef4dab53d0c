"""Runs one simulation from boundary specs, and writes its signals as CSV."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from app.json_safe import json_safe as json_safe  # its old home: importers of run_simulation use both
from pamcore.controllers import make_controller
from pamcore.metrics import CURVATURE_CUTOFF_HZ, RunMetrics, score
from pamcore.motion import MotionLimits, check_motion
from pamcore.plant import DEFAULT_PRESET, plant_preset
from pamcore.plant_file import plant_with_overrides
from pamcore.sim import SimulationResult, simulate
from pamcore.trajectory import PayloadSchedule, Trajectory

CSV_COLUMNS = (
    ("t_s", lambda r: r.t),
    ("theta_desired_deg", lambda r: np.degrees(r.theta_desired)),
    ("theta_deg", lambda r: np.degrees(r.theta)),
    ("theta_measured_deg", lambda r: np.degrees(r.theta_measured)),
    ("omega_deg_s", lambda r: np.degrees(r.omega)),
    ("pressure_kpa", lambda r: r.pressure_gauge / 1e3),
    ("pressure_measured_kpa", lambda r: r.pressure_measured / 1e3),
    ("pressure_desired_kpa", lambda r: r.pressure_desired / 1e3),
    ("u_v", lambda r: r.u),
    ("u_feedforward_v", lambda r: r.u_feedforward),
    ("u_feedback_v", lambda r: r.u_feedback),
    ("payload_kg", lambda r: r.payload_kg),
)


@dataclass(frozen=True)
class SimulationOutcome:
    result: SimulationResult
    metrics: RunMetrics  # on the measured angle, as a recorded run on the rig is scored
    true_metrics: RunMetrics  # on the true angle, which only a simulation has
    gains: dict[str, float]
    plant: str


def run_simulation(
    controller_name: str,
    gains: dict[str, float],
    trajectory: Trajectory,
    payload: PayloadSchedule,
    seed: int = 0,
    plant: str = DEFAULT_PRESET,
    plant_overrides: dict[str, Any] | None = None,
) -> SimulationOutcome:
    # the offline run refuses what the rig refuses: the same limits as the schemas and the supervisor
    check_motion(trajectory, MotionLimits())
    controller = make_controller(controller_name, gains)
    # overrides from a plant file (app/plant_file.py) on top of the preset; bad ones raise ParameterError
    params = plant_with_overrides(plant_preset(plant), plant_overrides or {})
    result = simulate(controller, trajectory, payload, plant=params, seed=seed)
    phases = trajectory.phases
    metrics = score(result.t, result.theta_desired, result.theta_measured, phases, CURVATURE_CUTOFF_HZ)
    true_metrics = score(result.t, result.theta_desired, result.theta, phases)
    return SimulationOutcome(result, metrics, true_metrics, controller.describe_gains(), plant)


def write_csv(result: SimulationResult, path: Path) -> None:
    columns = [(name, get(result)) for name, get in CSV_COLUMNS]
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([name for name, _ in columns])
        for row in zip(*(values for _, values in columns), strict=True):
            writer.writerow([f"{v:.6g}" for v in row])
