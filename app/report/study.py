"""The runs behind the paper's figures, and the findings checked on them.

The tests assert the same findings the report prints, from the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from pamcore.controllers import make_controller
from pamcore.controllers.gains import FuzzyGains
from pamcore.metrics import RunMetrics, combined_score, score, score_batch
from pamcore.sim import SimulationResult, simulate, simulate_batch
from pamcore.trajectory import PayloadChange, PayloadSchedule, Trajectory, lift_hold_return

COMBINED_FUZZY = {"g1": 0.4, "g2": 0.3, "h": 0.7}
FIG14_FUZZY = {"g1": 0.45, "g2": 0.3, "h": 0.7}
DISTURBANCE_KG = 27.0
DISTURBANCE_RAMP_S = 2.0
WINDUP_LIMIT_V = 0.3


@dataclass(frozen=True)
class Run:
    result: SimulationResult
    metrics: RunMetrics


def run(
    controller: str,
    payload: float | PayloadSchedule,
    trajectory: Trajectory | None = None,
    gains: dict[str, float] | None = None,
) -> Run:
    trajectory = trajectory or lift_hold_return()
    result = simulate(make_controller(controller, gains), trajectory, payload)
    return Run(result, score(result.t, result.theta_desired, result.theta, trajectory.phases))


@dataclass(frozen=True)
class Sweep:
    """Fig 5: fuzzy alone at 23 kg, g2 = 0.6, over a g1 x h grid."""

    g1: np.ndarray
    h: np.ndarray
    nu: np.ndarray  # (len(g1), len(h))
    omega: np.ndarray
    j: np.ndarray
    best_g1: float
    best_h: float


def fuzzy_sweep(g1: np.ndarray, h: np.ndarray, payload_kg: float = 23.0) -> Sweep:
    gain_sets = [FuzzyGains(g1=float(a), g2=0.6, h=float(b)) for a in g1 for b in h]
    trajectory = lift_hold_return()
    batch = simulate_batch(make_controller("fuzzy"), gain_sets, [payload_kg], trajectory)
    scores = score_batch(batch.t, batch.theta_desired, batch.theta)
    nu = scores.nu.reshape(len(g1), len(h))
    omega = scores.omega.reshape(len(g1), len(h))
    j = combined_score(nu, omega)
    i, k = np.unravel_index(int(np.argmin(j)), j.shape)
    return Sweep(g1, h, nu, omega, j, float(g1[i]), float(h[k]))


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


def stability(controller: str, payload_kg: float, gains: dict[str, float] | None = None) -> Stability:
    trajectory = lift_hold_return(hold_s=30.0)
    result = simulate(make_controller(controller, gains), trajectory, payload_kg)
    hold = trajectory.phase("hold")
    theta = np.degrees(result.theta)

    def ptp(a: float, b: float) -> float:
        window = (result.t >= hold.start_s + a) & (result.t < hold.start_s + b)
        return float(np.ptp(theta[window]))

    return Stability(controller, payload_kg, ptp(5.0, 15.0), ptp(20.0, 30.0))


@dataclass(frozen=True)
class Disturbance:
    """Fig 16: a person of 27 kg gets in during a long hold (over 2 s) and out again."""

    run: Run
    load_start_s: float
    unload_start_s: float
    deflection_deg: float
    recovered_after_s: float  # from the start of loading until |e| stays within 2 deg


def disturbance(controller: str = "ff+pid", base_kg: float = 0.0) -> Disturbance:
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
    r = run(controller, schedule, trajectory)
    t = r.result.t
    error = np.degrees(r.result.theta_desired - r.result.theta)
    window = (t >= load) & (t < unload)
    outside = np.nonzero(window & (np.abs(error) > 2.0))[0]
    recovered = float(t[outside[-1]] - load) if outside.size else 0.0
    return Disturbance(r, load, unload, float(np.max(error[window])), recovered)


@dataclass(frozen=True)
class Finding:
    figure: str
    claim: str
    paper: str
    measured: str
    holds: bool


@dataclass
class Study:
    quick: bool = False
    payload_runs: dict[tuple[str, float], Run] = field(default_factory=dict)
    sweep: Sweep | None = None
    km_values: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0]))
    km_runs: list[Run] = field(default_factory=list)
    windup: dict[str, Run] = field(default_factory=dict)
    disturbance: Disturbance | None = None
    stability: list[Stability] = field(default_factory=list)

    def get(self, controller: str, payload: float) -> Run:
        key = (controller, payload)
        if key not in self.payload_runs:
            gains = COMBINED_FUZZY if controller == "ff+fuzzy" else None
            self.payload_runs[key] = run(controller, payload, gains=gains)
        return self.payload_runs[key]

    def run_all(self) -> Study:
        for controller in ("pid", "fuzzy", "ff+pid", "ff+fuzzy"):
            for payload in (11.0, 23.0, 34.0, 45.0):
                self.get(controller, payload)
        n = 6 if self.quick else 12
        self.sweep = fuzzy_sweep(np.linspace(0.15, 1.2, n), np.linspace(0.25, 3.0, n))
        self.km_runs = [run("ff+fuzzy", 23.0, gains={**FIG14_FUZZY, "k_m": float(km)}) for km in self.km_values]
        self.windup = {
            "off": self.get("pid", 34.0),
            "bounded": run("pid", 34.0, gains={"integral_limit_v": WINDUP_LIMIT_V}),
        }
        self.disturbance = disturbance()
        payloads = (0.0, 23.0, 45.0) if self.quick else (0.0, 11.0, 23.0, 34.0, 45.0)
        self.stability = [
            stability(c, p, COMBINED_FUZZY if c == "ff+fuzzy" else None)
            for c in ("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy")
            for p in payloads
        ]
        return self

    def findings(self) -> list[Finding]:
        out: list[Finding] = []
        for payload in (11.0, 23.0, 45.0):
            rms = {
                c: self.get(c, payload).metrics.overall.rms_error_deg for c in ("pid", "fuzzy", "ff+pid", "ff+fuzzy")
            }
            worst_ff = max(rms["ff+pid"], rms["ff+fuzzy"])
            best_fb = min(rms["pid"], rms["fuzzy"])
            out.append(
                Finding(
                    "Fig 15",
                    f"feedforward beats feedback alone in RMS error at {payload:g} kg",
                    "the feedforward term increases accuracy in all stages",
                    ", ".join(f"{c} {v:.2f}°" for c, v in rms.items()),
                    worst_ff < best_fb,
                )
            )
        lift = [self.get("ff+fuzzy", p).metrics.phases["lift"].rms_error_deg for p in (11.0, 23.0, 45.0)]
        out.append(
            Finding(
                "Fig 6",
                "lift-ramp error of feedforward + fuzzy grows with payload",
                "error during the lift ramp increases with increasing payload",
                "lift RMS " + " < ".join(f"{v:.2f}°" for v in lift),
                bool(np.all(np.diff(lift) > 0)),
            )
        )
        off = self.windup["off"].metrics.overall.undershoot_deg
        bounded = self.windup["bounded"].metrics.overall.undershoot_deg
        out.append(
            Finding(
                "Fig 10",
                "PID alone at 34 kg undershoots below the rest angle after the return",
                "considerable overshoot past the rest position when the arm is lowered",
                f"{off:.2f}° below rest",
                off > 2.0,
            )
        )
        cut = 1.0 - bounded / off if off > 0 else 0.0
        out.append(
            Finding(
                "Fig 10",
                f"bounding the integral term at {WINDUP_LIMIT_V} V cuts that by >= 60 %",
                "could be mitigated by preventing the integral term from increasing over bounds",
                f"{bounded:.2f}° ({cut:.0%} less)",
                cut >= 0.6,
            )
        )
        lags = [self.get("fuzzy", p).metrics.overall.lag_s for p in (11.0, 23.0, 34.0)]
        out.append(
            Finding(
                "Fig 11/12",
                "fuzzy alone lags the lift ramp by 0.5-1.2 s",
                "consistent lag of about 0.75 s",
                ", ".join(f"{v:.2f} s" for v in lags),
                all(0.5 <= v <= 1.2 for v in lags),
            )
        )
        km_rms = [r.metrics.overall.rms_error_deg for r in self.km_runs]
        best = int(np.argmin(km_rms))
        out.append(
            Finding(
                "Fig 14",
                "the k_M sweep (0-2, 23 kg, ff+fuzzy) has an interior optimum",
                "optimal k_M = 0.5 by RMS error over 25 s",
                f"optimum k_M = {self.km_values[best]:g} ({km_rms[best]:.2f}° RMS; "
                f"{km_rms[0]:.2f}° at 0, {km_rms[-1]:.2f}° at {self.km_values[-1]:g})",
                0 < best < len(km_rms) - 1,
            )
        )
        d = self.disturbance
        assert d is not None
        out.append(
            Finding(
                "Fig 16",
                "27 kg loaded over 2 s at hold: ff+pid deflects 5-15°",
                "the system deflects by about 10 deg",
                f"{d.deflection_deg:.1f}°",
                5.0 <= d.deflection_deg <= 15.0,
            )
        )
        out.append(
            Finding(
                "Fig 16",
                "... and is back within 2° within 5 s of the start of loading",
                "soon recovers to the desired angle",
                f"{d.recovered_after_s:.2f} s",
                d.recovered_after_s <= 5.0,
            )
        )
        unbounded = [f"{s.controller} {s.payload_kg:g} kg" for s in self.stability if not s.bounded]
        out.append(
            Finding(
                "§6",
                "no listed gain set grows an oscillation at 0-45 kg (PID may hunt, bounded)",
                "stable because of the large passive damping",
                "all bounded" if not unbounded else "growing: " + ", ".join(unbounded),
                not unbounded,
            )
        )
        assert self.sweep is not None
        out.append(
            Finding(
                "Fig 5",
                "fuzzy g1 x h sweep at 23 kg has an interior J optimum",
                "optimum g1 = 0.45, h = 0.65",
                f"optimum g1 = {self.sweep.best_g1:.2f}, h = {self.sweep.best_h:.2f}",
                self.sweep.g1[0] < self.sweep.best_g1 < self.sweep.g1[-1]
                and self.sweep.h[0] < self.sweep.best_h < self.sweep.h[-1],
            )
        )
        return out
