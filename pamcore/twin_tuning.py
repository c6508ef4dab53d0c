"""Will gains tuned on the twin work on the arm? (issue 21, "tuning on the twin").

A hidden plant stands in for the arm: the `hysteretic` preset (paper-sim with hysteresis memory) with
eight identifiable parameters moved 10-40 %, drawn from a seed by pamcore/identify/hidden.py (the dead
time left alone here: the simulator rounds it to whole ticks, so it is not a smooth parameter). A model
is identified from a few of its lift-hold-return runs (pamcore.identify), then the Fig 5 grid (fuzzy
alone, 23 kg, g2 0.6, g1 x h) is swept on three plants: (a) the identified model, (b) the hidden plant
itself, (c) paper-sim. The three optima are run on the hidden plant and scored by eq 18 against the
hidden plant's own grid: J normalises nu and omega by their minima over a set of runs, so the one set is
the hidden plant's grid, and J(b) is the least J on it. The question is J(a)/J(b) (near 1: the twin's
gains are as good as the arm's own) and J(c)/J(b) (what tuning on the untouched model costs).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pamcore.batch import NU, OMEGA, score_runs
from pamcore.controllers import make_controller
from pamcore.controllers.gains import FuzzyGains, pack
from pamcore.identify import Identification, RecordedRun, identify, parameter_values
from pamcore.identify.hidden import HYSTERETIC_PARAMETERS, hidden_plant
from pamcore.metrics import W_NU, W_OMEGA
from pamcore.plant import PlantParams, default_plant, hysteretic_plant
from pamcore.sim import simulate
from pamcore.trajectory import Trajectory, lift_hold_return

FITTED = HYSTERETIC_PARAMETERS  # the fit does not know which ones moved
FIG5_PAYLOAD_KG = 23.0
FIG5_G2 = 0.6
# the identification runs: four lift-hold-return runs to fit, payloads across 0-45 kg, four controllers,
# and a fifth held out (10 -> 60 deg, 7 s)
RECORDED = (("ff+pid", 0.0), ("pid", 23.0), ("ff+fuzzy", 45.0), ("fuzzy", 11.0))
HOLDOUT = ("ff+pid", 34.0)
RECORDED_LIFT = lift_hold_return(
    rest_deg=10.0, hold_deg=60.0, rest_s=0.5, lift_s=2.5, hold_s=1.0, return_s=2.5, final_rest_s=0.5
)


def recorded_runs(
    plant: PlantParams,
    runs: Sequence[tuple[str, float]],
    trajectory: Trajectory = RECORDED_LIFT,
    seed: int = 0,
    dt: float = 1e-3,
) -> list[RecordedRun]:
    """Closed-loop runs on plant (default gains), recorded as the rig records them: measured signals."""
    out = []
    for k, (controller, payload_kg) in enumerate(runs):
        r = simulate(make_controller(controller), trajectory, payload_kg, plant=plant, dt=dt, seed=seed + k)
        name = f"{controller}@{payload_kg:g}"
        out.append(RecordedRun(r.t, r.u, r.theta_measured, r.pressure_measured, r.payload_kg, name=name))
    return out


def identified_twin(
    seed: int,
    recorded_lift: Trajectory = RECORDED_LIFT,
    recorded: Sequence[tuple[str, float]] = RECORDED,
    parameters: Sequence[str] = FITTED,
    starts: int = 1,
    dt: float = 1e-3,
) -> tuple[PlantParams, dict[str, float], Identification]:
    """The hidden plant of seed, its factors, and the model identified (on the `hysteretic` base) from
    its recorded runs, scored on the held-out one."""
    drawn = hidden_plant(seed, dead_times_s=())
    hidden, factors = drawn.plant, drawn.factors
    runs = recorded_runs(hidden, recorded, recorded_lift, seed=100 * seed, dt=dt)
    holdout = recorded_runs(hidden, [HOLDOUT], recorded_lift, seed=100 * seed + 50, dt=dt)
    return hidden, factors, identify(runs, holdout, hysteretic_plant(), parameters, starts=starts, seed=seed)


@dataclass(frozen=True)
class Fig5Grid:
    g1: np.ndarray
    h: np.ndarray
    nu: np.ndarray  # (len(g1), len(h))
    omega: np.ndarray

    def j(self, nu: np.ndarray | float, omega: np.ndarray | float) -> np.ndarray:
        """Eq 18 of runs against this grid's minima of nu and omega."""
        return W_NU * np.asarray(nu) / np.min(self.nu) + W_OMEGA * np.asarray(omega) / np.min(self.omega)

    def best(self) -> tuple[float, float]:
        i, k = np.unravel_index(int(np.argmin(self.j(self.nu, self.omega))), self.nu.shape)
        return float(self.g1[i]), float(self.h[k])

    def at(self, g1: float, h: float) -> tuple[float, float]:
        """(nu, omega) of the grid point (g1, h)."""
        i, k = int(np.argmin(np.abs(self.g1 - g1))), int(np.argmin(np.abs(self.h - h)))
        return float(self.nu[i, k]), float(self.omega[i, k])


def fig5_grid(
    plant: PlantParams,
    g1: np.ndarray,
    h: np.ndarray,
    trajectory: Trajectory | None = None,
    seed: int = 0,
    dt: float = 1e-3,
) -> Fig5Grid:
    """Fig 5's sweep on plant: fuzzy alone at 23 kg, g2 0.6, every (g1, h), scored on the measured angle."""
    c = make_controller("fuzzy")
    rows = np.stack([pack(FuzzyGains(g1=float(a), g2=FIG5_G2, h=float(b))) for a in g1 for b in h])
    n = rows.shape[0]
    m = score_runs(
        c.kind,
        c.model_vector,
        rows,
        [plant],
        np.zeros(n, dtype=np.int64),
        np.full(n, FIG5_PAYLOAD_KG),
        trajectory or lift_hold_return(),
        dt=dt,
        seed=seed,
    )
    shape = (len(g1), len(h))
    return Fig5Grid(np.asarray(g1, float), np.asarray(h, float), m[:, NU].reshape(shape), m[:, OMEGA].reshape(shape))


@dataclass(frozen=True)
class TunedOnTwin:
    factors: dict[str, float]  # the hidden plant's moves
    identification: Identification
    gains: dict[str, tuple[float, float]]  # (g1, h) tuned on "twin", "hidden", "paper-sim"
    j: dict[str, float]  # each of those gains run on the hidden plant, eq 18 against its grid

    @property
    def ratios(self) -> dict[str, float]:
        """J / J(gains tuned on the hidden plant itself)."""
        return {k: v / self.j["hidden"] for k, v in self.j.items()}

    def true_values(self, hidden: PlantParams) -> dict[str, float]:
        return parameter_values(hidden, self.identification.base, list(self.identification.parameters))


def tuned_on_twin(
    seed: int,
    g1: np.ndarray,
    h: np.ndarray,
    *,
    trajectory: Trajectory | None = None,
    recorded_lift: Trajectory = RECORDED_LIFT,
    recorded: Sequence[tuple[str, float]] = RECORDED,
    parameters: Sequence[str] = FITTED,
    starts: int = 1,
    dt: float = 1e-3,
) -> tuple[PlantParams, TunedOnTwin]:
    """The whole check for one hidden plant (seed): record, identify, tune on three plants, run on the hidden."""
    hidden, factors, found = identified_twin(seed, recorded_lift, recorded, parameters, starts, dt)
    grids = {
        "twin": fig5_grid(found.plant, g1, h, trajectory, seed, dt),
        "hidden": fig5_grid(hidden, g1, h, trajectory, seed, dt),
        "paper-sim": fig5_grid(default_plant(), g1, h, trajectory, seed, dt),
    }
    gains = {k: g.best() for k, g in grids.items()}
    on_hidden = grids["hidden"]
    j = {k: float(on_hidden.j(*on_hidden.at(*g))) for k, g in gains.items()}
    return hidden, TunedOnTwin(factors, found, gains, j)
