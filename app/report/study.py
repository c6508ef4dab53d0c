"""The runs behind the paper's figures, on the plant each figure needs (docs/model.md §2.3).

The simulation figures (5, 6, 7) run on `paper-sim`, the experimental ones (8-16) on `rig-like`. Every
run is scored on the measured angle, as the rig is; the true angle's scores are kept beside them.
The claims (app.report.claims) read these runs; the tests assert the claims from the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from app.report.plants import plant_of
from pamcore.batch import MAX_DEG, NU, OMEGA, RMS_DEG, score_runs
from pamcore.controllers import make_controller
from pamcore.controllers.gains import FuzzyGains, Gains, PIDGains, pack
from pamcore.metrics import CURVATURE_CUTOFF_HZ, RunMetrics, combined_score, score
from pamcore.plant import PlantParams, nominal_model
from pamcore.sim import SimulationResult, simulate, simulate_batch
from pamcore.trajectory import PayloadChange, PayloadSchedule, Trajectory, lift_hold_return, steps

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
NO_LOW_PASS_HZ = 500.0  # the gains' upper bound: at 1 kHz the filter then passes 76 % of a step per tick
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
    seed: int = 0,
) -> Run:
    trajectory = trajectory or lift_hold_return()
    c = make_controller(controller, gains)
    result = simulate(c, trajectory, payload, plant=plant_of(plant), seed=seed)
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
    max_error_deg: np.ndarray

    @property
    def steps(self) -> tuple[float, float]:
        return float(self.x[1] - self.x[0]), float(self.y[1] - self.y[0])

    def best(self, metric: str) -> tuple[float, float]:
        values = getattr(self, metric)
        i, k = np.unravel_index(int(np.argmin(values)), values.shape)
        return float(self.x[i]), float(self.y[k])


def scored(plant: str, controller: str, gain_sets: list[Gains], payloads_kg: list[float], seed: int = 0) -> np.ndarray:
    """The (runs, 4) score matrix of pamcore's scored batch kernel (no traces kept): run r is gain set
    r // P at payload r % P, on the measured angle, over the default lift-hold-return."""
    c = make_controller(controller)
    rows = np.repeat(np.stack([pack(g) for g in gain_sets]), len(payloads_kg), axis=0)
    payloads = np.tile(np.asarray(payloads_kg, dtype=float), len(gain_sets))
    index = np.zeros(len(payloads), dtype=np.int64)
    return score_runs(c.kind, c.model_vector, rows, [plant_of(plant)], index, payloads, lift_hold_return(), seed=seed)


def grid_sweep(
    plant: str,
    controller: str,
    gain_sets: list[Gains],
    x: np.ndarray,
    y: np.ndarray,
    x_name: str,
    y_name: str,
    payload: float,
    seed: int = 0,
) -> Grid:
    m = scored(plant, controller, gain_sets, [payload], seed)
    shape = (len(x), len(y))
    nu, omega = m[:, NU].reshape(shape), m[:, OMEGA].reshape(shape)
    rms, peak = m[:, RMS_DEG].reshape(shape), m[:, MAX_DEG].reshape(shape)
    return Grid(x_name, y_name, x, y, nu, omega, combined_score(nu, omega), rms, peak)


def fuzzy_grid(
    plant: str, g1: np.ndarray, h: np.ndarray, payload_kg: float = 23.0, seed: int = 0, g2: float = FIG5_G2
) -> Grid:
    """Fig 5: fuzzy alone at 23 kg, g2 = 0.6, over g1 x h."""
    sets: list[Gains] = [FuzzyGains(g1=float(a), g2=g2, h=float(b)) for a in g1 for b in h]
    return grid_sweep(plant, "fuzzy", sets, g1, h, "g1", "h", payload_kg, seed)


def pid_grid(plant: str, k_p: np.ndarray, k_i: np.ndarray, payload_kg: float = 23.0, seed: int = 0) -> Grid:
    """Figs 8-9: PID alone (k_D = 0) at 23 kg over k_P x k_I."""
    sets: list[Gains] = [PIDGains(k_p=float(a), k_i=float(b), k_d=0.0) for a in k_p for b in k_i]
    return grid_sweep(plant, "pid", sets, k_p, k_i, "k_p", "k_i", payload_kg, seed)


def fuzzy_g2_grid(plant: str, g1: np.ndarray, g2: np.ndarray, seed: int = 0, h: float = 0.7) -> Grid:
    """Fuzzy alone at 23 kg over g1 x g2 (h fixed): the g2 trend of the paper's §5.1.2."""
    sets: list[Gains] = [FuzzyGains(g1=float(a), g2=float(b), h=h) for a in g1 for b in g2]
    return grid_sweep(plant, "fuzzy", sets, g1, g2, "g1", "g2", 23.0, seed)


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


def stability(plant: str, controller: str, payloads_kg: tuple[float, ...], seed: int = 0) -> list[Stability]:
    trajectory = lift_hold_return(hold_s=30.0)
    c = make_controller(controller, gains_for(controller))
    batch = simulate_batch(c, [c.gains], list(payloads_kg), trajectory, plant=plant_of(plant), seed=seed)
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


def disturbance(plant: str = RIG, controller: str = "ff+pid", base_kg: float = 0.0, seed: int = 0) -> Disturbance:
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
    r = run(plant, controller, schedule, trajectory, gains_for(controller), seed)
    t = r.result.t
    error = np.degrees(r.result.theta_desired - r.result.theta_measured)
    window = (t >= load) & (t < unload)
    outside = np.nonzero(window & (np.abs(error) > 2.0))[0]
    recovered = float(t[outside[-1]] - load) if outside.size else 0.0
    return Disturbance(r, load, unload, float(np.max(error[window])), recovered)


def _axis(start: float, stop: float, step: float) -> np.ndarray:
    return np.round(np.arange(start, stop + step / 2, step), 6)


# Fig 5's grid over g1 0.15-1.05 x h 0.2-2.0: the step on which the J optimum has converged (the next finer
# grid moves it less than one step; Study.fig5_ladder shows it), and the coarser one the report used before
FIG5_STEP = (0.0375, 0.075)
FIG5_RANGE = ((0.15, 1.05), (0.2, 2.0))


def fig5_grid(plant: str, step: tuple[float, float], seed: int = 0) -> Grid:
    (a, b), (c, d) = FIG5_RANGE
    return fuzzy_grid(plant, _axis(a, b, step[0]), _axis(c, d, step[1]), seed=seed)


HIGH_SUPPLY_GAUGE_PA = 1.2e6


def hold_ptp_deg(r: Run, window_s: float = 3.0) -> float:
    """Peak-to-peak of the measured angle over the last window_s of the hold [deg]."""
    hold = r.result.trajectory.phase("hold")
    window = (r.result.t >= hold.end_s - window_s) & (r.result.t < hold.end_s)
    return float(np.degrees(np.ptp(r.result.theta_measured[window])))


def _run_on(
    plant: PlantParams, name: str, controller: str, payload_kg: float, gains: dict[str, float], seed: int
) -> Run:
    trajectory = lift_hold_return()
    c = make_controller(controller, gains)
    result = simulate(c, trajectory, payload_kg, plant=plant, seed=seed)
    phases = trajectory.phases
    measured = score(result.t, result.theta_desired, result.theta_measured, phases, CURVATURE_CUTOFF_HZ)
    return Run(name, result, c.describe_gains(), measured, score(result.t, result.theta_desired, result.theta, phases))


def hold_cycle_variants(plant: str, payload_kg: float = 23.0, seed: int = 0) -> dict[str, float]:
    """PID's hold peak-to-peak (last 3 s) on the plant and on variants of it or of the gains: which
    suspected cause of the limit cycle removes it (docs/model.md §7)."""
    base = plant_of(plant)
    table = list(base.valve.table_u_v)
    table[1] = 0.01  # the dead band's edge, 0.10 V, moved to 0.01 V
    variants: dict[str, tuple[PlantParams, dict[str, float]]] = {
        "as modelled": (base, {}),
        "dead band 0.01 V (from 0.1 V)": (replace(base, valve=replace(base.valve, table_u_v=tuple(table))), {}),
        "damping b 40 (from 20)": (replace(base, arm=replace(base.arm, viscous_nms=40.0)), {}),
        "no Coulomb friction": (replace(base, arm=replace(base.arm, coulomb_nm=0.0)), {}),
        "no output low-pass": (base, {"output_cutoff_hz": NO_LOW_PASS_HZ}),
        "k_I 0 (from 2.5)": (base, {"k_i": 0.0}),
        "k_P 5 (from 1.4)": (base, {"k_p": 5.0}),
    }
    return {
        name: hold_ptp_deg(_run_on(p, plant, "pid", payload_kg, gains, seed)) for name, (p, gains) in variants.items()
    }


def supply_run(
    plant: str, supply_gauge_pa: float, controller: str, payload_kg: float, gains: dict[str, float], seed: int = 0
) -> Run:
    """A run with plant and controller model both on another supply pressure (the paper's higher-supply remark)."""
    base, model = plant_of(plant), nominal_model()
    p = replace(base, valve=replace(base.valve, supply_gauge_pa=supply_gauge_pa))
    m = replace(model, valve=replace(model.valve, supply_gauge_pa=supply_gauge_pa))
    trajectory = lift_hold_return()
    c = make_controller(controller, gains, m)
    result = simulate(c, trajectory, payload_kg, plant=p, seed=seed)
    phases = trajectory.phases
    measured = score(result.t, result.theta_desired, result.theta_measured, phases, CURVATURE_CUTOFF_HZ)
    return Run(plant, result, c.describe_gains(), measured, score(result.t, result.theta_desired, result.theta, phases))


@dataclass(frozen=True)
class OpenLoop:
    """The arm at a static equilibrium with both valves shut (u = 0), pushed by a payload step: the
    passive air spring and damping alone bring it to rest, or do not."""

    angle_deg: float
    payload_kg: float
    first_swing_deg: float  # peak-to-peak of the true angle over the first second after the push
    last_ptp_deg: float  # peak-to-peak over the last 2 s
    settled_deg: float  # mean angle over the last 2 s

    @property
    def decay(self) -> float:
        return self.last_ptp_deg / self.first_swing_deg if self.first_swing_deg > 0 else 0.0


OPEN_LOOP_PUSH_KG = 5.0


def open_loop(plant: str, angle_deg: float, payload_kg: float, seed: int = 0) -> OpenLoop:
    push_s, duration_s = 1.0, 10.0
    trajectory = steps(initial_deg=angle_deg, steps_deg=[], duration_s=duration_s)
    schedule = PayloadSchedule(payload_kg, (PayloadChange(push_s, payload_kg + OPEN_LOOP_PUSH_KG, 0.05),))
    # zero gains: the feedback output is exactly 0 V, inside the valve's dead band, so both valves stay shut
    c = make_controller("pid", {"k_p": 0.0, "k_i": 0.0, "k_d": 0.0})
    r = simulate(c, trajectory, schedule, plant=plant_of(plant), seed=seed)
    theta = np.degrees(r.theta)

    def window(a: float, b: float) -> np.ndarray:
        return theta[(r.t >= a) & (r.t < b)]

    first = window(push_s, push_s + 1.0)
    last = window(duration_s - 2.0, duration_s)
    return OpenLoop(angle_deg, payload_kg, float(np.ptp(first)), float(np.ptp(last)), float(np.mean(last)))


@dataclass
class Study:
    """Every run of the report. quick: coarser k_I and k_M sweeps (same ranges), fewer stability payloads."""

    quick: bool = False
    seed: int = 0  # the sensor-noise realisation of every run
    check_grid: bool = False  # also run Fig 5 on the coarser and the next finer grid (fig5_ladder)
    sim_plant: str = SIM  # the simulation figures' plant
    rig_plant: str = RIG  # the experimental figures' plant
    runs: dict[tuple[str, str, float, tuple], Run] = field(default_factory=dict)
    fig5: Grid | None = None
    fig5_ladder: list[Grid] = field(default_factory=list)  # coarser, converged, finer (check_grid only)
    pid: dict[str, Grid] = field(default_factory=dict)  # 23 kg, per plant
    fig9_pid: dict[tuple[str, float], Grid] = field(default_factory=dict)  # (plant, payload)
    fig9_fuzzy: dict[tuple[str, float], Grid] = field(default_factory=dict)
    fig9_g2: dict[str, Grid] = field(default_factory=dict)  # per plant: fuzzy at 23 kg, g1 x g2 at h 0.7
    open_loop: list[OpenLoop] = field(default_factory=list)
    hold_variants: dict[str, float] = field(default_factory=dict)  # check_grid only: hold_cycle_variants
    high_supply: Run | None = None  # Fig 6's ff + fuzzy at 45 kg with HIGH_SUPPLY_GAUGE_PA
    km_values: np.ndarray = field(default_factory=lambda: np.zeros(0))
    km_runs: list[Run] = field(default_factory=list)
    windup_bounded: Run | None = None
    disturbance: Disturbance | None = None
    stability: list[Stability] = field(default_factory=list)

    def get(self, plant: str, controller: str, payload: float, gains: dict[str, float] | None = None) -> Run:
        gains = gains_for(controller) if gains is None else gains
        key = (plant, controller, payload, tuple(sorted(gains.items())))
        if key not in self.runs:
            self.runs[key] = run(plant, controller, payload, gains=gains, seed=self.seed)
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
        # Fig 5 keeps its converged grid in quick mode too: its verdict depends on the grid's step
        self.fig5 = fig5_grid(sim, FIG5_STEP, self.seed)
        if self.check_grid:
            coarse = fig5_grid(sim, (2 * FIG5_STEP[0], 2 * FIG5_STEP[1]), self.seed)
            finer = fig5_grid(sim, (FIG5_STEP[0] / 2, FIG5_STEP[1] / 2), self.seed)
            self.fig5_ladder = [coarse, self.fig5, finer]
            self.hold_variants = hold_cycle_variants(rig, 23.0, self.seed)
        # k_P reaches down to 0.2 so that an optimum below the paper's 1.4 is inside the grid, not on its edge
        k_p, k_i = _axis(0.2, 2.6, 0.4), _axis(0.5, 4.0, 1.0 if self.quick else 0.5)
        g1, h = _axis(0.15, 1.05, 0.15), _axis(0.2, 2.0, 0.3)
        for plant in (sim, rig):
            for payload in EXPERIMENT_PAYLOADS:
                self.fig9_pid[plant, payload] = pid_grid(plant, k_p, k_i, payload, self.seed)
                self.fig9_fuzzy[plant, payload] = fuzzy_grid(plant, g1, h, payload, self.seed, g2=FIG14_FUZZY["g2"])
            self.fig9_g2[plant] = fuzzy_g2_grid(plant, g1, _axis(0.1, 1.0, 0.15), self.seed)
        self.pid = {plant: self.fig9_pid[plant, 23.0] for plant in (sim, rig)}
        self.km_values = _axis(0.0, 2.0, 0.25 if self.quick else 0.1)
        self.km_runs = [self.get(rig, "ff+fuzzy", 23.0, {**FIG14_FUZZY, "k_m": float(k)}) for k in self.km_values]
        self.get(rig, "fuzzy", 23.0, FIG14_FUZZY)  # the paper's reading of k_M = 0
        self.windup_bounded = self.get(rig, "pid", 34.0, {"integral_limit_v": WINDUP_LIMIT_V})
        self.disturbance = disturbance(rig, seed=self.seed)
        payloads = (0.0, 23.0, 45.0) if self.quick else (0.0, 11.0, 23.0, 34.0, 45.0)
        self.stability = [
            s for c in ("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy") for s in stability(rig, c, payloads, self.seed)
        ]
        self.open_loop = [open_loop(rig, a, m, self.seed) for a in (30.0, 60.0, 80.0) for m in (0.0, 23.0, 45.0)]
        self.high_supply = supply_run(sim, HIGH_SUPPLY_GAUGE_PA, "ff+fuzzy", 45.0, FIG6_FF_FUZZY, self.seed)
        self.get(rig, "pid", 23.0, {"output_cutoff_hz": NO_LOW_PASS_HZ})  # §3.1.1: PID without its output low-pass
        return self
