"""Tuning jobs as the operator writes them: which gains over which ranges, at which payloads, on which
trajectory and plant, and what to minimise. Shape and finiteness are checked here; what depends on the
controller (its gains and their bounds) and the size of the job are checked by app.tuning.spec."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.schemas.common import Out
from app.schemas.gains import ControllerName
from app.schemas.motion import Finite, LiftHoldReturnSpec, Payload, TrajectorySpec

GainName = Annotated[str, Field(min_length=1, max_length=40)]
StrictFinite = Annotated[float, Field(strict=True, allow_inf_nan=False)]  # a boolean is not a number here
# a JSON array arrives as a list: the pair itself is not strict, its numbers are
Range = Annotated[tuple[StrictFinite, StrictFinite], Field(strict=False)]
JobKind = Literal["grid", "optuna", "robust"]
JobStatus = Literal["queued", "running", "completed", "cancelled", "failed", "interrupted"]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)  # a boolean is not a gain


class GainAxis(_In):
    """One tuned gain: its range, and for a grid (and the candidates of a robust study) its point count."""

    name: GainName
    low: Finite
    high: Finite
    points: int = Field(5, ge=1, le=201, description="grid points from low to high, inclusive")
    log: bool = Field(False, description="log-spaced grid / log-uniform search (low must be > 0)")

    @model_validator(mode="after")
    def _ordered(self) -> GainAxis:
        if self.low > self.high:
            raise ValueError(f"{self.name}: low {self.low} is above high {self.high}")
        if self.log and self.low <= 0:
            raise ValueError(f"{self.name}: a log axis needs low > 0")
        return self


class PerturbationSpec(_In):
    """Ranges [low, high] of the plant parameters a robust study draws uniformly (pamcore.perturb)."""

    muscle_force_scale: Range = (0.85, 1.05)
    friction_scale: Range = (0.8, 1.4)
    inertia_scale: Range = (0.9, 1.2)
    low_pressure_deficit_pa: Range = (0.0, 150e3)


class PlantModelRef(_In):
    """A stored plant model (app/services/models.py) as the tuned plant: its newest fit, or `version`
    (pinned to the version found when the job is queued, so a resumed job tunes the same plant)."""

    model: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.+-]+$")]
    version: Annotated[int, Field(ge=1, le=2**31 - 1)] | None = None


class TuningSpec(_In):
    kind: JobKind = "grid"
    controller: ControllerName
    gains: list[GainAxis] = Field(min_length=1, max_length=3)
    fixed_gains: dict[GainName, Finite] = Field(default_factory=dict, max_length=20)
    payloads_kg: list[Payload] = Field(default_factory=lambda: [23.0], min_length=1, max_length=10)
    trajectory: TrajectorySpec = Field(default_factory=LiftHoldReturnSpec)
    plant: Literal["paper-sim", "rig-like"] | PlantModelRef = "paper-sim"
    seed: int = Field(0, ge=0, le=2**31 - 1, description="sensor noise, plant draws and the optimiser")
    w_nu: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = 0.25
    w_omega: Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)] = 0.75
    # optuna
    objective: Literal["j", "nu_omega"] = Field("j", description="J over the payloads, or nu and omega (Pareto)")
    trials: int = Field(60, ge=1, le=5000)
    trials_per_batch: int = Field(16, ge=1, le=512, description="trials asked at once and simulated as one batch")
    # robust
    draws: int = Field(20, ge=1, le=2000, description="plant draws per candidate and payload")
    perturbation: PerturbationSpec = Field(default_factory=PerturbationSpec)

    @model_validator(mode="after")
    def _distinct(self) -> TuningSpec:
        names = [g.name for g in self.gains]
        if len(set(names)) != len(names):
            raise ValueError(f"gains: each gain once, got {names}")
        both = set(names) & set(self.fixed_gains)
        if both:
            raise ValueError(f"fixed_gains: {sorted(both)} are also tuned")
        if self.w_nu + self.w_omega <= 0:
            raise ValueError("w_nu + w_omega must be positive")
        return self


class ProgressOut(Out):
    points_done: int
    points_total: int
    rate_points_s: float | None
    eta_s: float | None
    elapsed_s: float | None


class JobOut(Out):
    id: int
    status: JobStatus
    status_reason: str | None
    kind: JobKind
    controller: str
    operator: str
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None
    spec: dict[str, Any]
    progress: ProgressOut
    result: dict[str, Any] | None = None
    points: list[dict[str, Any]] | None = None


class JobList(Out):
    total: int
    jobs: list[JobOut]


class SchedulePoint(_In):
    payload_kg: Payload
    gains: dict[GainName, Finite | None] = Field(max_length=20)


class ScheduleIn(_In):
    """A payload schedule by hand (points) or from a finished job's best gains per payload (from_job)."""

    name: Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[\w .+-]+$")]
    controller: ControllerName | None = None
    points: list[SchedulePoint] | None = Field(None, min_length=1, max_length=20)
    from_job: int | None = Field(None, ge=1, le=2**31 - 1)
    metric: Literal["j", "mean_j", "worst_j"] = Field("j", description="which optimum of the job per payload")
    slew_s: Annotated[float, Field(ge=0.0, le=60.0, allow_inf_nan=False)] = 1.0
    add_knots: bool = Field(
        False,
        description="where the check finds the schedule worse than the best fixed set, put a knot there "
        "(until it is worse nowhere on 0-45 kg); else the answer's check only says where it loses",
    )

    @model_validator(mode="after")
    def _one_source(self) -> ScheduleIn:
        if (self.points is None) == (self.from_job is None):
            raise ValueError("give either points or from_job")
        if self.points is not None and self.controller is None:
            raise ValueError("a schedule by hand names its controller")
        return self


class ScheduleOut(Out):
    id: int
    name: str
    version: int
    controller: str
    payloads_kg: list[float]
    gains: list[dict[str, float | None]]
    slew_s: float
    check: dict[str, Any] | None = Field(
        None, description="the save's check against the best fixed gains, 0-45 kg by 1 kg, and the knots it added"
    )
    source_job_id: int | None
    created_by: str
    created_at: datetime
