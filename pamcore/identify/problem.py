"""The least-squares problem of a fit: parameter vector in, weighted residuals out, its Jacobian, one
solve from one start, and the covariance at the optimum (docs/identification.md §2, "Fit", "Intervals")."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import norm

from pamcore.identify.parameters import PARAMETERS, plant_for
from pamcore.identify.runs import DIFF_STEP, NUISANCE, RecordedRun, nuisance_bounds, replay_run
from pamcore.plant import PlantParams

UNIDENTIFIABLE_SPAN = 0.1  # a simultaneous 95 % half-width over this fraction of the range: not identified
RANK_TOLERANCE = 1e-7  # singular values below this fraction of the largest: the null space


@dataclass
class Problem:
    """The training runs and the weighting: parameter vector in, weighted residuals out."""

    base: PlantParams
    names: tuple[str, ...]
    runs: Sequence[RecordedRun]
    sigma_angle: float
    sigma_pressure: float
    low: np.ndarray = field(init=False)
    span: np.ndarray = field(init=False)
    evaluations: int = 0
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)  # narrower than a parameter's own

    def __post_init__(self) -> None:
        b = np.array([self.bounds.get(n) or PARAMETERS[n].bounds(self.base) for n in self.names], dtype=float)
        self.low, self.span = b[:, 0], b[:, 1] - b[:, 0]
        self._cache: tuple[np.ndarray, np.ndarray] | None = None

    # the vector z: the parameters scaled to [0, 1] of their range, then per run (angle, pressure) offsets
    # from its first samples' means in units of NUISANCE_*
    @property
    def size(self) -> int:
        return len(self.names) + NUISANCE * len(self.runs)

    def values(self, z: np.ndarray) -> dict[str, float]:
        return {n: float(self.low[k] + z[k] * self.span[k]) for k, n in enumerate(self.names)}

    def scaled(self, values: Mapping[str, float]) -> np.ndarray:
        return np.array([(values[n] - self.low[k]) / self.span[k] for k, n in enumerate(self.names)])

    def plant(self, z: np.ndarray) -> PlantParams:
        return plant_for(self.base, self.values(z))

    def residuals_of(self, plant: PlantParams, z_nuisance: np.ndarray) -> np.ndarray:
        packed = plant.pack()
        parts = []
        for r, run in enumerate(self.runs):
            parts.append(self._run_residuals(plant, packed, run, z_nuisance[NUISANCE * r : NUISANCE * (r + 1)]))
        self.evaluations += 1
        return np.concatenate(parts)

    def _run_residuals(self, plant: PlantParams, packed: np.ndarray, run: RecordedRun, z0: np.ndarray) -> np.ndarray:
        theta, pressure = replay_run(plant, packed, run, z0)
        out = np.concatenate(((theta - run.theta) / self.sigma_angle, (pressure - run.pressure) / self.sigma_pressure))
        # a candidate that sends the replay off (stops, overflow) is far, not undefined
        return np.where(np.isfinite(out), out, 1e6)

    def fun(self, z: np.ndarray) -> np.ndarray:
        f = self.residuals_of(self.plant(z), z[len(self.names) :])
        self._cache = (z.copy(), f)
        return f

    def jac(self, z: np.ndarray) -> np.ndarray:
        """Forward differences; the runs' nuisance columns are disjoint, so all runs' angle offsets move
        in one replay, all speeds in another, all pressure offsets in a third."""
        f0 = self._cache[1] if self._cache is not None and np.array_equal(self._cache[0], z) else self.fun(z)
        n = len(self.names)
        jac = np.zeros((f0.size, self.size))
        for k in range(n):
            h = DIFF_STEP * max(1.0, abs(z[k]))
            if z[k] + h > 1.0:
                h = -h
            zk = z.copy()
            zk[k] += h
            jac[:, k] = (self.residuals_of(self.plant(zk), zk[n:]) - f0) / h
        plant = self.plant(z)
        rows = np.cumsum([0] + [2 * run.t.size for run in self.runs])
        for which in range(NUISANCE):
            h = DIFF_STEP
            zk = z.copy()
            zk[n + which :: NUISANCE] += h
            df = (self.residuals_of(plant, zk[n:]) - f0) / h
            for r in range(len(self.runs)):
                col = n + NUISANCE * r + which
                jac[rows[r] : rows[r + 1], col] = df[rows[r] : rows[r + 1]]
        return jac


@dataclass(frozen=True)
class Fit:
    z: np.ndarray
    cost: float
    jac: np.ndarray
    residuals: np.ndarray


def solve(problem: Problem, z0: np.ndarray, max_nfev: int) -> Fit:
    n = len(problem.names)
    lo = np.concatenate((np.zeros(n), nuisance_bounds(len(problem.runs))[0]))
    hi = np.concatenate((np.ones(n), nuisance_bounds(len(problem.runs))[1]))
    result = least_squares(
        problem.fun,
        np.clip(z0, lo, hi),
        jac=problem.jac,
        bounds=(lo, hi),
        method="trf",
        x_scale=1.0,
        xtol=1e-10,
        ftol=1e-10,
        gtol=1e-10,
        max_nfev=max_nfev,
    )
    return Fit(result.x, float(result.cost), result.jac, result.fun)


def signal_blocks(runs: Sequence[RecordedRun]) -> list[tuple[int, int]]:
    """Row ranges of the residual vector that are one signal of one run (angle, pressure, per run)."""
    out, row = [], 0
    for run in runs:
        for _ in range(2):
            out.append((row, row + run.t.size))
            row += run.t.size
    return out


def covariance(fit: Fit, count: int, blocks: Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Covariance of the first `count` scaled parameters, and for each the weight it has in the
    Jacobian's numerical null space.

    Newey-West (Bartlett kernel, T^(1/3) lags within each signal) around (J^T J)^+: with white residuals
    it is s^2 (J^T J)^-1, and where the model misses something the residuals run together in time, and
    the interval widens as it should rather than claiming the thousands of samples as independent."""
    jac, r = fit.jac, fit.residuals
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    keep = s > RANK_TOLERANCE * s[0]
    bread = (vt[keep].T / s[keep] ** 2) @ vt[keep]
    g = jac * r[:, None]
    meat = np.zeros((jac.shape[1], jac.shape[1]))
    for start, end in blocks:
        gb = g[start:end]
        meat += gb.T @ gb
        lags = int((end - start) ** (1.0 / 3.0))
        for lag in range(1, lags + 1):
            c = gb[lag:].T @ gb[:-lag]
            meat += (1.0 - lag / (lags + 1.0)) * (c + c.T)
    cov = bread @ meat @ bread
    null = np.sqrt(np.sum(vt[~keep][:, :count] ** 2, axis=0)) if not keep.all() else np.zeros(count)
    return cov[:count, :count], null


def simultaneous_z(count: int) -> float:
    """Half-width in standard deviations of intervals that hold all `count` parameters at once with 95 %
    (Bonferroni): each parameter's own 95 % would miss one of nine parameters about half the time."""
    return float(norm.ppf(1.0 - 0.05 / (2.0 * max(count, 1))))
