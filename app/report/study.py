"""The runs behind the paper's figures, on the plant each figure needs (docs/model.md §2.3).

The simulation figures (5, 6, 7) run on `paper-sim`, the experimental ones (8-16) on `rig-like`. Every
run is scored on the measured angle, as the rig is; the true angle's scores are kept beside them.
The claims (app.report.claims) read these runs; the tests assert the claims from the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pamcore.controllers import make_controller
from pamcore.controllers.gains import FeedforwardFuzzyGains, FuzzyGains, PIDGains
from pamcore.metrics import CURVATURE_CUTOFF_HZ, RunMetrics, combined_score, score, score_batch
from pamcore.plant import plant_preset
from pamcore.sim import SimulationResult, simulate, simulate_batch
from pamcore.trajectory import PayloadChange, PayloadSchedule, Trajectory, lift_hold_return

SIM = "paper-sim"
RIG = "rig-like"
# the paper's gains, figure by figure (its §4.2 and §5.2)
FIG6_FF_FUZZY = {"g1": 0.4, "g2": 0.3, "h": 0.7, "k_m": 1.0}
FIG7_FF_PID = {"k_p": 5.0, "k_i": 2.0, "k_d": 0.0, "k_m": 1.0}
FIG13_FF_FUZZY = {"g1": 0.4, "g2": 0.3, "h": 0.7, "k_m": 0.5}
FIG14_FUZZY = {"g1": 0.45, "g2": 0.3, "h": 0.7}
FIG15_FF_PID = {"k_p": 5.0, "k_i": 2.0, "k_d": 0.0, "k_m": 0.5}
FIG5_G2 = 0.6
DISTURBANCE_KG = 27.0
DISTURBANCE_RAMP_S = 2.0
WINDUP_LIMIT_V = 0.3
EXPERIMENT_PAYLOADS = (11.0, 23.0, 34.0)  # Figs 8-12
SIMULATION_PAYLOADS = (11.0, 23.0, 45.0)  # Figs 6-7


def gains_for(controller: str) -> dict[str, float]:
    """The gains the experimental figures use for a controller (fuzzy and PID alone: the defaults)."""
    return {"ff+fuzzy": FIG13_FF_FUZZY, "ff+pid": FIG15_FF_PID}.get(controller, {})


@dataclass(frozen=True)
class Run:
    plant: str
    result: SimulationResult
    gains: dict[str, float]  # every gain the controller ran with, as it reported them
    metrics: RunMetrics  # on the measured angle (the rig's signal)
    true_metrics: RunMetrics  # on the true angle (simulation only)


def run(
    plant: str,
    controller: str,
    payload: float | PayloadSchedule,
    trajectory: Trajectory | None = None,
    gains: dict[str, float] | None = None,
) -> Run:
    trajectory = trajectory or lift_hold_return()
    c = make_controller(controller, gains)
    result = simulate(c, trajectory, payload, plant=plant_preset(plant))
    phases = trajectory.phases
    measured = score(result.t, result.theta_desired, result.theta_measured, phases, CURVATURE_CUTOFF_HZ)
    return Run(plant, result, c.describe_gains(), measured, score(result.t, result.theta_desired, result.theta, phases))


@dataclass(frozen=True)
class Grid:
    """A batched sweep over two gains at one payload: nu, omega, J (eq 18) and their optima."""

    x_name: str
    y_name: str
    x: np.ndarray
    y: np.ndarray
    nu: np.ndarray  # (len(x), len(y))
    omega: np.ndarray
    j: np.ndarray
    rms_error_deg: np.ndarray

    def best(self, metric: str) -> tuple[float, float]:
        values = getattr(self, metric)
        i, k = np.unravel_index(int(np.argmin(values)), values.shape)
        return float(self.x[i]), float(self.y[k])


def grid_sweep(
    plant: str, controller: str, gain_sets: list, x: np.ndarray, y: np.ndarray, x_name: str, y_name: str, payload: float
) -> Grid:
    trajectory = lift_hold_return()
    batch = simulate_batch(make_controller(controller), gain_sets, [payload], trajectory, plant=plant_preset(plant))
    s = score_batch(batch.t, batch.theta_desired, batch.theta_measured, curvature_cutoff_hz=CURVATURE_CUTOFF_HZ)
    shape = (len(x), len(y))
    nu, omega = s.nu.reshape(shape), s.omega.reshape(shape)
    return Grid(x_name, y_name, x, y, nu, omega, combined_score(nu, omega), s.rms_error_deg.reshape(shape))


def fuzzy_grid(plant: str, g1: np.ndarray, h: np.ndarray, payload_kg: float = 23.0) -> Grid:
    """Fig 5: fuzzy alone at 23 kg, g2 = 0.6, over g1 x h."""
    sets = [FuzzyGains(g1=float(a), g2=FIG5_G2, h=float(b)) for a in g1 for b in h]
    return grid_sweep(plant, "fuzzy", sets, g1, h, "g1", "h", payload_kg)


def pid_grid(plant: str, k_p: np.ndarray, k_i: np.ndarray, payload_kg: float = 23.0) -> Grid:
    """Figs 8-9: PID alone (k_D = 0) at 23 kg over k_P x k_I."""
    sets = [PIDGains(k_p=float(a), k_i=float(b), k_d=0.0) for a in k_p for b in k_i]
    return grid_sweep(plant, "pid", sets, k_p, k_i, "k_p", "k_i", payload_kg)


def km_batch_rms(plant: str, k_m: np.ndarray, payload_kg: float = 23.0) -> np.ndarray:
    """RMS error [deg] over 25 s of ff+fuzzy (Fig 14 gains) at each k_M, batched."""
    sets = [FeedforwardFuzzyGains(**FIG14_FUZZY, k_m=float(k)) for k in k_m]
    trajectory = lift_hold_return()
    batch = simulate_batch(make_controller("ff+fuzzy"), sets, [payload_kg], trajectory, plant=plant_preset(plant))
    return score_batch(batch.t, batch.theta_desired, batch.theta_measured).rms_error_deg


@dataclass(frozen=True)
class Stability:
    """Peak-to-peak angle over two windows of a long hold: an oscillation that grows shows late > early."""

    controller: str
    payload_kg: float
    early_ptp_deg: float
    late_ptp_deg: float

    @property
    def bounded(self) -> bool:
        return self.late_ptp_deg <= max(1.25 * self.early_ptp_deg, 1.0)


def stability(plant: str, controller: str, payloads_kg: tuple[float, ...]) -> list[Stability]:
    trajectory = lift_hold_return(hold_s=30.0)
    c = make_controller(controller, gains_for(controller))
    batch = simulate_batch(c, [c.gains], list(payloads_kg), trajectory, plant=plant_preset(plant))
    hold = trajectory.phase("hold")
    out = []
    for row, payload in enumerate(payloads_kg):
        theta = np.degrees(batch.theta_measured[row])

        def ptp(a: float, b: float, theta: np.ndarray = theta) -> float:
            window = (batch.t >= hold.start_s + a) & (batch.t < hold.start_s + b)
            return float(np.ptp(theta[window]))

        out.append(Stability(controller, payload, ptp(5.0, 15.0), ptp(20.0, 30.0)))
    return out


@dataclass(frozen=True)
class Disturbance:
    """Fig 16: a person of 27 kg gets in during a long hold (over 2 s) and out again."""

    run: Run
    load_start_s: float
    unload_start_s: float
    deflection_deg: float
    recovered_after_s: float  # from the start of loading until |e| stays within 2 deg


def disturbance(plant: str = RIG, controller: str = "ff+pid", base_kg: float = 0.0) -> Disturbance:
    trajectory = lift_hold_return(hold_s=20.0)
    hold = trajectory.phase("hold")
    load, unload = hold.start_s + 2.0, hold.start_s + 12.0
    schedule = PayloadSchedule(
        base_kg,
        (
            PayloadChange(load, base_kg + DISTURBANCE_KG, DISTURBANCE_RAMP_S),
            PayloadChange(unload, base_kg, DISTURBANCE_RAMP_S),
        ),
    )
    r = run(plant, controller, schedule, trajectory, gains_for(controller))
    t = r.result.t
    error = np.degrees(r.result.theta_desired - r.result.theta_measured)
    window = (t >= load) & (t < unload)
    outside = np.nonzero(window & (np.abs(error) > 2.0))[0]
    recovered = float(t[outside[-1]] - load) if outside.size else 0.0
    return Disturbance(r, load, unload, float(np.max(error[window])), recovered)


def _axis(start: float, stop: float, step: float) -> np.ndarray:
    return np.round(np.arange(start, stop + step / 2, step), 6)


@dataclass
class Study:
    """Every run of the report. quick: coarser k_I and k_M sweeps (same ranges), fewer stability payloads."""

    quick: bool = False
    sim_plant: str = SIM  # the simulation figures' plant
    rig_plant: str = RIG  # the experimental figures' plant
    runs: dict[tuple[str, str, float, tuple], Run] = field(default_factory=dict)
    fig5: Grid | None = None
    pid: dict[str, Grid] = field(default_factory=dict)
    km_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    km_runs: list[Run] = field(default_factory=list)
    windup_bounded: Run | None = None
    disturbance: Disturbance | None = None
    stability: list[Stability] = field(default_factory=list)

    def get(self, plant: str, controller: str, payload: float, gains: dict[str, float] | None = None) -> Run:
        gains = gains_for(controller) if gains is None else gains
        key = (plant, controller, payload, tuple(sorted(gains.items())))
        if key not in self.runs:
            self.runs[key] = run(plant, controller, payload, gains=gains)
        return self.runs[key]

    def run_all(self) -> Study:
        sim, rig = self.sim_plant, self.rig_plant
        for payload in SIMULATION_PAYLOADS:
            self.get(sim, "ff+fuzzy", payload, FIG6_FF_FUZZY)
            self.get(sim, "ff+pid", payload, FIG7_FF_PID)
        for controller in ("pid", "fuzzy", "ff+pid", "ff+fuzzy"):
            for payload in (11.0, 23.0, 34.0, 45.0):
                self.get(rig, controller, payload)
        self.get(sim, "ff+fuzzy", 45.0, FIG13_FF_FUZZY)
        # Fig 5 keeps its grid in quick mode too: its verdict depends on the grid's step
        self.fig5 = fuzzy_grid(sim, _axis(0.15, 1.05, 0.075), _axis(0.2, 2.0, 0.15))
        k_p, k_i = _axis(1.0, 2.6, 0.4), _axis(0.5, 4.0, 1.0 if self.quick else 0.5)
        self.pid = {plant: pid_grid(plant, k_p, k_i) for plant in (sim, rig)}
        self.km_values = _axis(0.0, 2.0, 0.25 if self.quick else 0.1)
        self.km_runs = [self.get(rig, "ff+fuzzy", 23.0, {**FIG14_FUZZY, "k_m": float(k)}) for k in self.km_values]
        self.get(rig, "fuzzy", 23.0, FIG14_FUZZY)  # the paper's reading of k_M = 0
        self.windup_bounded = self.get(rig, "pid", 34.0, {"integral_limit_v": WINDUP_LIMIT_V})
        self.disturbance = disturbance(rig)
        payloads = (0.0, 23.0, 45.0) if self.quick else (0.0, 11.0, 23.0, 34.0, 45.0)
        self.stability = [s for c in ("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy") for s in stability(rig, c, payloads)]
        return self
