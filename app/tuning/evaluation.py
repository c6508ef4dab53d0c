"""What every tuning job shares: its progress, the sink its points go to, and the evaluation of a set of
candidate runs over an executor, chunk by chunk, each chunk's points reported as it completes."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from app.tuning.spec import DT, Plan
from app.tuning.work import Chunk, Executor, chunk_size, make_chunks
from pamcore.batch import MAX_DEG, NU, OMEGA, RMS_DEG


class Cancelled(Exception):
    pass


@dataclass
class Progress:
    total: int
    done: int = 0
    started: float = field(default_factory=time.monotonic)

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.started

    @property
    def rate(self) -> float | None:
        elapsed = self.elapsed_s
        return self.done / elapsed if self.done and elapsed > 0 else None

    @property
    def eta_s(self) -> float | None:
        rate = self.rate
        return (self.total - self.done) / rate if rate else None

    def as_dict(self) -> dict[str, Any]:
        return {
            "points_done": self.done,
            "points_total": self.total,
            "rate_points_s": self.rate,
            "eta_s": self.eta_s,
            "elapsed_s": self.elapsed_s,
        }


class Sink(Protocol):
    def points(self, rows: list[dict[str, Any]]) -> None: ...

    def progress(self, progress: Progress) -> None: ...

    def set_j(self, j: dict[int, float]) -> None:
        """J of points by index, once the whole set is known (grid and robust)."""
        ...

    def drop(self, idx: list[int]) -> None:
        """Forget stored points (a resumed study's trials that never finished)."""
        ...


class NullSink:
    def points(self, rows: list[dict[str, Any]]) -> None:
        pass

    def progress(self, progress: Progress) -> None:
        pass

    def set_j(self, j: dict[int, float]) -> None:
        pass

    def drop(self, idx: list[int]) -> None:
        pass


@dataclass
class Runs:
    """A list of runs: candidate, payload and draw of each, and their score matrix as it fills."""

    candidate: np.ndarray
    payload: np.ndarray  # index into plan.payloads
    draw: np.ndarray
    gain_rows: np.ndarray
    tuned: list[dict[str, float]]  # tuned gains of each candidate
    trial: np.ndarray | None = None  # optuna trial number of each run
    first: int = 0
    scores: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.scores = np.full((self.candidate.size, 4), np.nan)


def evaluate(
    plan: Plan,
    runs: Runs,
    executor: Executor,
    sink: Sink,
    progress: Progress,
    cancelled: Callable[[], bool],
    chunk_runs: int | None = None,
) -> None:
    payloads = np.asarray(plan.payloads)[runs.payload]
    controller = plan.controller(plan.base)
    size = chunk_runs or chunk_size(runs.candidate.size, executor.workers)
    chunks = make_chunks(
        controller.kind,
        controller.model_vector,
        runs.gain_rows,
        plan.plants,
        runs.draw,
        payloads,
        plan.trajectory,
        size=size,
        seed=plan.spec.seed,
        dt=DT,
        first=runs.first,
    )

    def done(chunk: Chunk, scores: np.ndarray) -> None:
        lo = chunk.first - runs.first
        runs.scores[lo : lo + chunk.runs] = scores
        rows = []
        for r in range(lo, lo + chunk.runs):
            c, p, d = int(runs.candidate[r]), int(runs.payload[r]), int(runs.draw[r])
            rows.append(
                {
                    "idx": runs.first + r,
                    "candidate": c,
                    "trial": int(runs.trial[r]) if runs.trial is not None else None,
                    "gains": runs.tuned[c],
                    "payload_kg": plan.payloads[p],
                    "draw": d if plan.draws is not None else None,
                    "plant": plan.draw_dict(d),
                    "nu": float(runs.scores[r, NU]),
                    "omega": float(runs.scores[r, OMEGA]),
                    "j": None,
                    "rms_error_deg": float(runs.scores[r, RMS_DEG]),
                    "max_error_deg": float(runs.scores[r, MAX_DEG]),
                }
            )
        sink.points(rows)
        progress.done += chunk.runs
        sink.progress(progress)

    if not executor.run(chunks, done, cancelled):
        raise Cancelled


def normalised_j(nu: np.ndarray, omega: np.ndarray, w_nu: float, w_omega: float) -> np.ndarray:
    """Eq 18 along the last axis (the candidates); a set whose minimum is zero gives nan, not a division error."""
    nu_min = np.min(nu, axis=-1, keepdims=True)
    om_min = np.min(omega, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((nu_min > 0) & (om_min > 0), w_nu * nu / nu_min + w_omega * omega / om_min, np.nan)


def gain_dict(plan: Plan) -> dict[str, float]:
    return {k: float(v) for k, v in plan.controller(plan.base).describe_gains().items()}
