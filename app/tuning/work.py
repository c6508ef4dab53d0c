"""The unit of work sent to a worker: a chunk of runs for pamcore's scored batch, and where chunks run.

A chunk carries everything its runs need (gain rows, the plants they use, payloads, the trajectory), so a
worker on another machine needs pamlab installed and nothing else. Each run's result depends on its own
inputs only, so how a job is cut into chunks and where they run cannot change a number.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from pamcore.batch import score_runs
from pamcore.plant import PlantParams
from pamcore.trajectory import Trajectory

MAX_CHUNK_RUNS = 64
CHUNKS_PER_WORKER = 4


@dataclass(frozen=True)
class Chunk:
    first: int  # index of its first run in the job's list
    kind: int
    model_vector: np.ndarray
    gain_rows: np.ndarray  # (runs, G)
    plants: tuple[PlantParams, ...]
    plant_index: np.ndarray  # (runs,) into plants
    payloads_kg: np.ndarray  # (runs,)
    trajectory: Trajectory
    dt: float
    seed: int

    @property
    def runs(self) -> int:
        return int(self.gain_rows.shape[0])


def evaluate(chunk: Chunk) -> np.ndarray:
    """The (runs, 4) score matrix of a chunk (pamcore.batch.SCORE_NAMES)."""
    return score_runs(
        chunk.kind,
        chunk.model_vector,
        chunk.gain_rows,
        chunk.plants,
        chunk.plant_index,
        chunk.payloads_kg,
        chunk.trajectory,
        dt=chunk.dt,
        seed=chunk.seed,
    )


def chunk_size(runs: int, workers: int) -> int:
    """Several chunks per worker (so the last ones balance), none larger than MAX_CHUNK_RUNS."""
    return max(1, min(MAX_CHUNK_RUNS, math.ceil(runs / (CHUNKS_PER_WORKER * max(workers, 1)))))


def make_chunks(
    kind: int,
    model_vector: np.ndarray,
    gain_rows: np.ndarray,
    plants: Sequence[PlantParams],
    plant_index: np.ndarray,
    payloads_kg: np.ndarray,
    trajectory: Trajectory,
    *,
    size: int,
    seed: int,
    dt: float,
    first: int = 0,
) -> list[Chunk]:
    out = []
    for start in range(0, gain_rows.shape[0], size):
        sl = slice(start, start + size)
        used = np.unique(plant_index[sl])
        remap = {int(j): i for i, j in enumerate(used)}
        out.append(
            Chunk(
                first=first + start,
                kind=kind,
                model_vector=model_vector,
                gain_rows=np.ascontiguousarray(gain_rows[sl]),
                plants=tuple(plants[int(j)] for j in used),
                plant_index=np.array([remap[int(j)] for j in plant_index[sl]], dtype=np.int64),
                payloads_kg=np.ascontiguousarray(payloads_kg[sl], dtype=float),
                trajectory=trajectory,
                dt=dt,
                seed=seed,
            )
        )
    return out


class Executor(Protocol):
    @property
    def workers(self) -> int: ...

    def run(
        self, chunks: list[Chunk], on_done: Callable[[Chunk, np.ndarray], None], cancelled: Callable[[], bool]
    ) -> bool:
        """Evaluate every chunk, calling on_done as each finishes (in any order); False if cancelled."""
        ...


class LocalExecutor:
    """In this process, one chunk after another (numba's threads share the batch)."""

    workers = 1

    def run(
        self, chunks: list[Chunk], on_done: Callable[[Chunk, np.ndarray], None], cancelled: Callable[[], bool]
    ) -> bool:
        for chunk in chunks:
            if cancelled():
                return False
            on_done(chunk, evaluate(chunk))
        return True


class DaskExecutor:
    """On a dask.distributed cluster: one task per chunk, results taken as they complete."""

    def __init__(self, client: Any) -> None:
        self.client = client

    @property
    def workers(self) -> int:
        return max(1, len(self.client.scheduler_info(n_workers=-1)["workers"]))

    def run(
        self, chunks: list[Chunk], on_done: Callable[[Chunk, np.ndarray], None], cancelled: Callable[[], bool]
    ) -> bool:
        from distributed import as_completed

        futures = self.client.map(evaluate, chunks, pure=False)
        by_key = {f.key: chunk for f, chunk in zip(futures, chunks, strict=True)}
        try:
            for future in as_completed(futures):
                if cancelled():
                    return False
                on_done(by_key[future.key], future.result())
        finally:
            self.client.cancel([f for f in futures if not f.done()])
        return True


def time_responses(
    controller: str,
    gain_sets: dict[str, dict[str, float | None]],
    payload_kg: float,
    trajectory: Trajectory,
    plant: PlantParams,
    every: int = 20,
    seed: int = 0,
) -> dict[str, Any]:
    """The measured angle [deg] of one run per labelled gain set (the paper's Fig 8d), every n-th tick."""
    from pamcore.controllers import make_controller
    from pamcore.sim import simulate

    out: dict[str, Any] = {"payload_kg": payload_kg, "series": {}}
    for label, gains in gain_sets.items():
        r = simulate(make_controller(controller, gains), trajectory, payload_kg, plant=plant, seed=seed)
        out["t"] = r.t[::every].tolist()
        out["theta_desired_deg"] = np.degrees(r.theta_desired[::every]).tolist()
        out["series"][label] = np.degrees(r.theta_measured[::every]).tolist()
    return out
