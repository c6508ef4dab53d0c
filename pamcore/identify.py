"""Identification: fit chosen plant parameters to recorded runs by bounded nonlinear least squares.

Each run's recorded valve command is replayed open loop through the simulator's own plant step
(pamcore.replay), and the replayed angle and pressure are compared with the measured ones over the whole
run: simulation error, not one-step-ahead prediction, so a model that fits drifts no more than the arm.
The fit starts from the base preset and from a few points around it (multi-start); each run's initial
angle, speed and pressure are fitted alongside (nuisance parameters, from the run's first samples).

The result carries simultaneous 95 % intervals from the Jacobian at the optimum (a Newey-West
covariance around (J^T J)^-1), and
which parameters the runs cannot identify: those in the Jacobian's numerical null space, or whose
interval spans more than a tenth of their range. Those are put back to the base value (not returned as
noise) and the rest are refitted. docs/identification.md describes the method and the parameters.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import norm

from pamcore.closed_loop import plant_state
from pamcore.params import ParameterError
from pamcore.plant import PlantParams
from pamcore.plant_file import overrides_of
from pamcore.replay import replay
from pamcore.valve import COMMAND_LIMIT_V

UNIDENTIFIABLE_SPAN = 0.1  # a simultaneous 95 % half-width over this fraction of the range: not identified
RANK_TOLERANCE = 1e-7  # singular values below this fraction of the largest: the null space
NUISANCE_ANGLE_RAD = math.radians(5.0)  # initial angle fitted within this of the first samples' mean
NUISANCE_PRESSURE_PA = 100e3  # initial pressure fitted within this of the first samples' mean
NUISANCE_RATE_RAD_S = math.radians(20.0)  # initial joint speed fitted within this of rest
NUISANCE = 3  # per run: initial angle, speed and pressure
FIRST_SAMPLES = 20
MIN_SAMPLES = 100
DIFF_STEP = 1e-6  # forward-difference step, in units of each parameter's range


@dataclass(frozen=True)
class Parameter:
    """One identifiable quantity, expressed through real PlantParams fields (or a multiplier on one)."""

    name: str
    unit: str
    doc: str
    bounds: Callable[[PlantParams], tuple[float, float]]
    get: Callable[[PlantParams, PlantParams], float]  # (plant, base) -> value
    put: Callable[[PlantParams, PlantParams, float], PlantParams]  # (plant, base, value) -> plant


def _arm(plant: PlantParams, **changes: float) -> PlantParams:
    return dataclasses.replace(plant, arm=dataclasses.replace(plant.arm, **changes))


def _valve(plant: PlantParams, **changes: Any) -> PlantParams:
    return dataclasses.replace(plant, valve=dataclasses.replace(plant.valve, **changes))


def _muscle(plant: PlantParams, **changes: Any) -> PlantParams:
    return dataclasses.replace(plant, muscle=dataclasses.replace(plant.muscle, **changes))


def _dead_band_table(table: tuple[float, ...], dead_band_v: float) -> tuple[float, ...]:
    """The area table's breakpoints above 0 V moved affinely so that the first opening one (the dead
    band's edge) sits at dead_band_v and the full-open one stays at 5 V."""
    edge = table[1]
    stretch = (COMMAND_LIMIT_V - dead_band_v) / (COMMAND_LIMIT_V - edge)
    return (table[0], *(dead_band_v + (u - edge) * stretch for u in table[1:-1]), table[-1])


def _dead_band(plant: PlantParams) -> float:
    if plant.valve.table_fraction[1] != 0.0:
        raise ParameterError(
            "valve_dead_band_v", "the valve's area table has no dead band (fraction > 0 at its 2nd point)"
        )
    return plant.valve.table_u_v[1]


def _payload_offset(plant: PlantParams, base: PlantParams, offset_kg: float) -> PlantParams:
    """A point mass at the payload's place, folded into the link: gravity and inertia exactly as a payload
    offset_kg heavier (eq 8), so that the model stays PlantParams fields."""
    arm = base.arm
    mass = arm.arm_mass_kg + offset_kg
    moment = arm.arm_mass_kg * arm.com_distance_m + offset_kg * arm.link_length_m
    if mass < 0.1 or moment < 0.0:
        raise ParameterError("payload_offset_kg", f"{offset_kg} kg leaves the link with negative mass or moment")
    # pack() multiplies I_z by inertia_scale: the point mass's m l^2 is not the link's to scale
    inertia = arm.link_inertia_kgm2 + offset_kg * arm.link_length_m**2 / plant.inertia_scale
    return _arm(plant, arm_mass_kg=mass, com_distance_m=moment / mass, link_inertia_kgm2=inertia)


def _held_offset(plant: PlantParams, base: PlantParams) -> float:
    """The payload offset folded into plant relative to base (0 for a plant that carries none)."""
    return (plant.arm.arm_mass_kg - base.arm.arm_mass_kg) if plant.arm.link_length_m == base.arm.link_length_m else 0.0


# in the order they are applied: the payload offset last, as it reads the final inertia scale
PARAMETERS: dict[str, Parameter] = {
    p.name: p
    for p in (
        Parameter(
            "viscous_damping_nms",
            "N m s/rad",
            "viscous damping b as the plant has it (arm.viscous_nms x friction_scale)",
            lambda b: (0.0, 100.0),
            lambda p, b: p.arm.viscous_nms * p.friction_scale,
            lambda p, b, v: _arm(p, viscous_nms=v / p.friction_scale),
        ),
        Parameter(
            "coulomb_friction_nm",
            "N m",
            "Coulomb friction tau_c as the plant has it (arm.coulomb_nm x friction_scale)",
            lambda b: (0.0, 20.0),
            lambda p, b: p.arm.coulomb_nm * p.friction_scale,
            lambda p, b, v: _arm(p, coulomb_nm=v / p.friction_scale),
        ),
        Parameter(
            "muscle_force_scale",
            "-",
            "plant/model ratio of muscle force (muscle_force_scale)",
            lambda b: (0.5, 1.5),
            lambda p, b: p.muscle_force_scale,
            lambda p, b, v: dataclasses.replace(p, muscle_force_scale=v),
        ),
        Parameter(
            "low_pressure_deficit_pa",
            "Pa",
            "force deficit at low pressure (low_pressure_deficit_pa)",
            lambda b: (0.0, 2e5),
            lambda p, b: p.low_pressure_deficit_pa,
            lambda p, b, v: dataclasses.replace(p, low_pressure_deficit_pa=v),
        ),
        Parameter(
            "valve_discharge_scale",
            "-",
            "multiplier on the base's valve.discharge_coefficient (the valve's flow scale)",
            lambda b: (max(0.3, 0.1 / b.valve.discharge_coefficient), min(2.0, 1.0 / b.valve.discharge_coefficient)),
            lambda p, b: p.valve.discharge_coefficient / b.valve.discharge_coefficient,
            lambda p, b, v: _valve(p, discharge_coefficient=b.valve.discharge_coefficient * v),
        ),
        Parameter(
            "valve_dead_band_v",
            "V",
            "|u| below which the valve stays shut: valve.table_u_v[1], the table above it stretched to 5 V",
            lambda b: (0.01, 1.0),
            lambda p, b: _dead_band(p),
            lambda p, b, v: _valve(p, table_u_v=_dead_band_table(p.valve.table_u_v, v)),
        ),
        Parameter(
            "dead_time_s",
            "s",
            "transport delay valve to muscle (valve_delay_s; the simulator rounds it to whole ticks)",
            lambda b: (0.0, 0.03),
            lambda p, b: p.valve_delay_s,
            lambda p, b, v: dataclasses.replace(p, valve_delay_s=v),
        ),
        Parameter(
            "inertia_scale",
            "-",
            "plant/model ratio of the link's I_z (inertia_scale)",
            lambda b: (0.5, 2.0),
            lambda p, b: p.inertia_scale,
            lambda p, b, v: dataclasses.replace(p, inertia_scale=v),
        ),
        Parameter(
            "extension_elastic_scale",
            "-",
            "eq 7 scale on F_L + F_T (muscle.extension_elastic_scale): the hysteresis branch",
            lambda b: (0.0, 2.0),
            lambda p, b: p.muscle.extension_elastic_scale,
            lambda p, b, v: _muscle(p, extension_elastic_scale=v),
        ),
        Parameter(
            "extension_bracket_scale",
            "-",
            "eq 7 scale on the bladder bracket (muscle.extension_bracket_scale): the hysteresis branch",
            lambda b: (0.0, 2.0),
            lambda p, b: p.muscle.extension_bracket_scale,
            lambda p, b, v: _muscle(p, extension_bracket_scale=v),
        ),
        Parameter(
            "hysteresis_travel_m",
            "m",
            "hysteresis memory: contraction from one force branch to the other (hysteresis_travel_m, "
            "docs/model.md §2.4); fit it on a base that has memory, 0 there being the velocity blend",
            lambda b: (0.5e-3, 20e-3),
            lambda p, b: p.hysteresis_travel_m,
            lambda p, b, v: dataclasses.replace(p, hysteresis_travel_m=v),
        ),
        Parameter(
            "payload_offset_kg",
            "kg",
            "a mass at the payload's place the recorded payload misses: folded into arm mass, centre and I_z",
            lambda b: (-2.0, 10.0),
            _held_offset,
            _payload_offset,
        ),
    )
}
DEFAULT_PARAMETERS = (
    "viscous_damping_nms",
    "coulomb_friction_nm",
    "muscle_force_scale",
    "low_pressure_deficit_pa",
    "valve_discharge_scale",
    "valve_dead_band_v",
    "dead_time_s",
    "inertia_scale",
    "payload_offset_kg",
)


def check_parameters(names: Sequence[str]) -> tuple[str, ...]:
    """The names in PARAMETERS order; ParameterError for an unknown one, a repeat, or none."""
    if not names:
        raise ParameterError("parameters", "name at least one parameter")
    for name in names:
        if name not in PARAMETERS:
            raise ParameterError("parameters", f"{name!r} is not one of {sorted(PARAMETERS)}")
    if len(set(names)) != len(names):
        raise ParameterError("parameters", "a parameter is named twice")
    return tuple(n for n in PARAMETERS if n in names)


def check_bounds(
    base: PlantParams, names: Sequence[str], bounds: Mapping[str, tuple[float, float]]
) -> dict[str, tuple[float, float]]:
    """Narrower search ranges, checked: each of a chosen parameter, finite, low < high, inside the
    parameter's own range; ParameterError (field "bounds.NAME") otherwise."""
    out = {}
    for name, pair in bounds.items():
        field_name = f"bounds.{name}"
        if name not in names:
            raise ParameterError(field_name, f"{name!r} is not one of the parameters fitted ({', '.join(names)})")
        low, high = (float(v) for v in pair)
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ParameterError(field_name, "must be finite")
        if not low < high:
            raise ParameterError(field_name, f"low {low:g} is not below high {high:g}")
        own_low, own_high = PARAMETERS[name].bounds(base)
        if low < own_low or high > own_high:
            where = f"[{low:g}, {high:g}] is outside the parameter's range [{own_low:g}, {own_high:g}]"
            raise ParameterError(field_name, where)
        out[name] = (low, high)
    return out


def plant_for(base: PlantParams, values: Mapping[str, float]) -> PlantParams:
    """base with each named parameter set (in PARAMETERS order)."""
    plant = base
    for name, parameter in PARAMETERS.items():
        if name in values:
            plant = parameter.put(plant, base, float(values[name]))
    return plant


def parameter_values(plant: PlantParams, base: PlantParams, names: Sequence[str]) -> dict[str, float]:
    """Each named parameter's value in plant (relative to base where the parameter is)."""
    return {name: float(PARAMETERS[name].get(plant, base)) for name in names}


@dataclass(frozen=True)
class RecordedRun:
    """One recorded run: uniformly sampled, SI, pressures gauge, angle and pressure as measured."""

    t: np.ndarray  # s
    u: np.ndarray  # V, the command sent at each tick
    theta: np.ndarray  # rad, measured
    pressure: np.ndarray  # Pa gauge, measured
    payload_kg: np.ndarray  # the payload on the arm as recorded
    name: str = "run"

    def __post_init__(self) -> None:
        arrays = {}
        for key in ("t", "u", "theta", "pressure", "payload_kg"):
            value = np.asarray(getattr(self, key), dtype=float)
            if value.ndim != 1:
                raise ParameterError(f"{self.name}.{key}", "must be one-dimensional")
            if not np.all(np.isfinite(value)):
                raise ParameterError(f"{self.name}.{key}", "must be finite (no NaN or inf samples)")
            arrays[key] = value
            object.__setattr__(self, key, value)
        n = arrays["t"].size
        if n < MIN_SAMPLES:
            raise ParameterError(f"{self.name}.t", f"has {n} samples; identification needs at least {MIN_SAMPLES}")
        for key, value in arrays.items():
            if value.size != n:
                raise ParameterError(f"{self.name}.{key}", f"has {value.size} samples, t has {n}")
        steps = np.diff(arrays["t"])
        dt = float(np.median(steps))
        if dt <= 0.0 or np.max(np.abs(steps - dt)) > 1e-6 * max(dt, 1e-9) + 1e-9:
            raise ParameterError(f"{self.name}.t", "must rise in equal steps (one sample per control tick)")
        if np.any(arrays["payload_kg"] < 0.0):
            raise ParameterError(f"{self.name}.payload_kg", "must be >= 0")

    @property
    def dt(self) -> float:
        return float(np.median(np.diff(self.t)))


@dataclass(frozen=True)
class Identification:
    base: PlantParams
    plant: PlantParams  # base with the identified parameters (the others at base)
    parameters: dict[str, float]  # every chosen parameter: fitted, or the base value where not identifiable
    intervals: dict[str, tuple[float, float] | None]  # 95 %; None where not identifiable
    identifiable: dict[str, bool]
    fit: dict[str, float | None]
    starts: int
    evaluations: int  # replays of the training runs (a Jacobian column is one)
    cost: float  # 0.5 sum of squared weighted residuals at the optimum

    @property
    def overrides(self) -> dict[str, Any]:
        """The model as a plant file's overrides on the base (pamcore.plant_file)."""
        return overrides_of(self.plant, self.base)

    def as_dict(self) -> dict[str, Any]:
        return {
            "parameters": self.parameters,
            "intervals": {k: (list(v) if v is not None else None) for k, v in self.intervals.items()},
            "identifiable": self.identifiable,
            "fit": self.fit,
            "overrides": self.overrides,
            "starts": self.starts,
            "evaluations": self.evaluations,
        }


@dataclass
class _Problem:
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


def first_state(run: RecordedRun, z0: np.ndarray | None = None, p_atm: float = 101_325.0) -> np.ndarray:
    """(theta, omega, absolute pressure) at the run's first tick: its first samples' mean angle and
    pressure, at rest, moved by the nuisance offsets z0 (angle, speed, pressure in units of NUISANCE_*):
    a run starts where the arm was, not always at rest (after a positioning ramp, or an arm settling)."""
    za, zw, zp = (0.0, 0.0, 0.0) if z0 is None else (float(z0[0]), float(z0[1]), float(z0[2]))
    theta0 = float(np.mean(run.theta[:FIRST_SAMPLES])) + za * NUISANCE_ANGLE_RAD
    p0 = float(np.mean(run.pressure[:FIRST_SAMPLES])) + zp * NUISANCE_PRESSURE_PA
    return plant_state(theta0, zw * NUISANCE_RATE_RAD_S, p0 + p_atm)


def replay_run(
    plant: PlantParams, packed: np.ndarray, run: RecordedRun, z0: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The run's recorded command through plant: (true angle [rad], gauge pressure [Pa]) at each tick."""
    theta = np.empty(run.t.size)
    pressure = np.empty(run.t.size)
    x0 = first_state(run, z0, plant.valve.atmosphere_pa)
    replay(packed, run.u, run.payload_kg, x0, plant.valve_delay_s / run.dt, run.dt, theta, pressure)
    return theta, pressure


def _nuisance_bounds(count: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full(NUISANCE * count, -1.0), np.full(NUISANCE * count, 1.0)


def fit_initial_states(plant: PlantParams, runs: Sequence[RecordedRun]) -> list[np.ndarray]:
    """Each run's initial (angle, speed, pressure) offsets that fit plant best, the plant held fixed: how a
    held-out run is started, so that the model (not its first samples' noise) is what is scored."""
    out = []
    packed = plant.pack()
    sigma_a, sigma_p = _sigmas(plant)
    for run in runs:

        def residual(z: np.ndarray, run: RecordedRun = run) -> np.ndarray:
            theta, pressure = replay_run(plant, packed, run, z)
            r = np.concatenate(((theta - run.theta) / sigma_a, (pressure - run.pressure) / sigma_p))
            return np.where(np.isfinite(r), r, 1e6)

        lo, hi = _nuisance_bounds(1)
        result = least_squares(residual, np.zeros(NUISANCE), bounds=(lo, hi), diff_step=DIFF_STEP, max_nfev=30)
        out.append(result.x)
    return out


def _sigmas(plant: PlantParams) -> tuple[float, float]:
    """Sensor noise of the base as the residuals' initial weights: angle noise with quantisation, pressure."""
    angle = math.hypot(math.radians(plant.angle_noise_deg), math.radians(plant.angle_quantum_deg) / math.sqrt(12.0))
    return max(angle, math.radians(0.01)), max(plant.pressure_noise_pa, 100.0)


def rms_errors(
    plant: PlantParams, runs: Sequence[RecordedRun], initial: Sequence[np.ndarray] | None = None
) -> tuple[float, float]:
    """(angle RMS [deg], pressure RMS [kPa]) of plant's replay against the runs' measurements, pooled."""
    initial = initial if initial is not None else fit_initial_states(plant, runs)
    packed = plant.pack()
    da, dp = [], []
    for run, z0 in zip(runs, initial, strict=True):
        theta, pressure = replay_run(plant, packed, run, z0)
        da.append(theta - run.theta)
        dp.append(pressure - run.pressure)
    a, p = np.concatenate(da), np.concatenate(dp)
    return math.degrees(float(np.sqrt(np.mean(a * a)))), float(np.sqrt(np.mean(p * p))) / 1e3


@dataclass(frozen=True)
class _Fit:
    z: np.ndarray
    cost: float
    jac: np.ndarray
    residuals: np.ndarray


def _solve(problem: _Problem, z0: np.ndarray, max_nfev: int) -> _Fit:
    n = len(problem.names)
    lo = np.concatenate((np.zeros(n), _nuisance_bounds(len(problem.runs))[0]))
    hi = np.concatenate((np.ones(n), _nuisance_bounds(len(problem.runs))[1]))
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
    return _Fit(result.x, float(result.cost), result.jac, result.fun)


def _blocks(runs: Sequence[RecordedRun]) -> list[tuple[int, int]]:
    """Row ranges of the residual vector that are one signal of one run (angle, pressure, per run)."""
    out, row = [], 0
    for run in runs:
        for _ in range(2):
            out.append((row, row + run.t.size))
            row += run.t.size
    return out


def _covariance(fit: _Fit, count: int, blocks: Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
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


def identify(
    runs: Sequence[RecordedRun],
    holdout: Sequence[RecordedRun],
    base: PlantParams,
    parameters: Sequence[str] | None = None,
    *,
    starts: int = 3,
    seed: int = 0,
    max_nfev: int = 40,
    bounds: Mapping[str, tuple[float, float]] | None = None,
) -> Identification:
    """Fit the named parameters (default DEFAULT_PARAMETERS) of base to runs; score on holdout.

    `starts`: the base itself and starts - 1 points drawn around it (a quarter of each range either
    side, seeded). `bounds`: a narrower [low, high] searched for some of the parameters (check_bounds).
    ParameterError for an unknown parameter, bounds crossed or outside the parameter's range, or no runs.
    """
    if not runs:
        raise ParameterError("runs", "name at least one recorded run to fit")
    if starts < 1:
        raise ParameterError("starts", "must be at least 1")
    names = check_parameters(list(parameters) if parameters is not None else list(DEFAULT_PARAMETERS))
    searched = check_bounds(base, names, bounds or {})
    sigma_a, sigma_p = _sigmas(base)
    problem = _Problem(base, names, runs, sigma_a, sigma_p, bounds=searched)
    z_base = np.concatenate((problem.scaled(parameter_values(base, base, names)), np.zeros(NUISANCE * len(runs))))
    if np.any(z_base[: len(names)] < 0.0) or np.any(z_base[: len(names)] > 1.0):
        bad = names[int(np.argmax((z_base[: len(names)] < 0) | (z_base[: len(names)] > 1)))]
        raise ParameterError(bad, "the base's value is outside the range identification searches")
    rng = np.random.default_rng(seed)
    candidates = [z_base]
    for _ in range(starts - 1):
        z = z_base.copy()
        z[: len(names)] = np.clip(z_base[: len(names)] + rng.uniform(-0.25, 0.25, len(names)), 0.0, 1.0)
        candidates.append(z)
    best = min((_solve(problem, z0, max_nfev) for z0 in candidates), key=lambda f: f.cost)

    # reweight each channel by its own residual spread, so that neither angle nor pressure dominates
    # by a wrong guess of the sensors' noise, and polish from the best start
    half = [2 * run.t.size for run in runs]
    angle_rows = np.concatenate(
        [np.arange(h // 2) + off for h, off in zip(half, np.cumsum([0, *half[:-1]]), strict=True)]
    )
    mask = np.zeros(best.residuals.size, dtype=bool)
    mask[angle_rows] = True
    problem.sigma_angle *= float(np.sqrt(np.mean(best.residuals[mask] ** 2)))
    problem.sigma_pressure *= float(np.sqrt(np.mean(best.residuals[~mask] ** 2)))
    best = _solve(problem, best.z, max_nfev)

    active = list(names)
    fixed: dict[str, float] = {}
    evaluations = 0
    for _ in range(len(names)):
        cov, null = _covariance(best, len(active), _blocks(runs))
        half_width = simultaneous_z(len(active)) * np.sqrt(np.maximum(np.diag(cov), 0.0))  # in units of each range
        lost = [n for k, n in enumerate(active) if null[k] > 0.1 or half_width[k] > UNIDENTIFIABLE_SPAN]
        if not lost:
            break
        for n in lost:
            fixed[n] = PARAMETERS[n].get(base, base)
        keep = [k for k, n in enumerate(active) if n not in lost]
        active = [active[k] for k in keep]
        if not active:
            break
        values = problem.values(best.z)
        evaluations += problem.evaluations
        problem = _Problem(base, tuple(active), runs, problem.sigma_angle, problem.sigma_pressure, bounds=searched)
        z0 = np.concatenate((problem.scaled({n: values[n] for n in active}), best.z[len(names) :]))
        names = tuple(active)
        best = _solve(problem, z0, max_nfev)

    values = problem.values(best.z) if active else {}
    plant = plant_for(base, {**fixed, **values})
    intervals: dict[str, tuple[float, float] | None] = {n: None for n in fixed}
    if active:
        cov, _ = _covariance(best, len(active), _blocks(runs))
        z = simultaneous_z(len(active))
        for k, n in enumerate(active):
            w = z * math.sqrt(max(float(cov[k, k]), 0.0)) * float(problem.span[k])
            intervals[n] = (values[n] - w, values[n] + w)
    chosen = check_parameters([*fixed, *active])
    fitted = parameter_values(plant, base, chosen)
    nuisance = best.z[len(active) :]
    train_a, train_p = rms_errors(plant, runs, [nuisance[NUISANCE * r : NUISANCE * (r + 1)] for r in range(len(runs))])
    fit: dict[str, float | None] = {
        "train_angle_rms_deg": train_a,
        "train_pressure_rms_kpa": train_p,
        "holdout_angle_rms_deg": None,
        "holdout_pressure_rms_kpa": None,
        "base_holdout_angle_rms_deg": None,
        "base_holdout_pressure_rms_kpa": None,
    }
    if holdout:
        fit["holdout_angle_rms_deg"], fit["holdout_pressure_rms_kpa"] = rms_errors(plant, holdout)
        fit["base_holdout_angle_rms_deg"], fit["base_holdout_pressure_rms_kpa"] = rms_errors(base, holdout)
    return Identification(
        base=base,
        plant=plant,
        parameters=fitted,
        intervals={n: intervals[n] for n in chosen},
        identifiable={n: n in active for n in chosen},
        fit=fit,
        starts=starts,
        evaluations=evaluations + problem.evaluations,
        cost=best.cost,
    )
