"""The three kinds of tuning job, over any executor: a grid sweep, an Optuna optimisation, a robust study.

Scores (docs/model.md §8, eq 15-18) are on the measured angle. J of a grid or robust job is eq 18 within each
(payload, plant draw): nu and omega normalised by their minimum over the candidates, so a one-payload grid
gives the J map of the paper's Fig 5. An Optuna study cannot normalise by a minimum it has not seen, so
its J normalises by the runs at the base gains (the controller's defaults with the fixed gains), evaluated
first at each payload; its stored points carry that J.

A job reports each chunk's points to a sink as the chunk completes (so an interrupted job keeps what it
had) and returns its summary.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from app.tuning.spec import DT, Plan
from app.tuning.work import Chunk, Executor, chunk_size, make_chunks
from pamcore.batch import MAX_DEG, NU, OMEGA, RMS_DEG
from pamcore.controllers.gains import pack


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
class _Runs:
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


def _evaluate(
    plan: Plan,
    runs: _Runs,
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


def _candidate_runs(plan: Plan) -> _Runs:
    c_count, p_count, d_count = len(plan.candidates), len(plan.payloads), len(plan.plants)
    c, p, d = np.meshgrid(np.arange(c_count), np.arange(p_count), np.arange(d_count), indexing="ij")
    rows = np.stack([pack(plan.gains_of(t)) for t in plan.candidates])
    return _Runs(c.ravel(), p.ravel(), d.ravel(), rows[c.ravel()], plan.candidates)


def normalised_j(nu: np.ndarray, omega: np.ndarray, w_nu: float, w_omega: float) -> np.ndarray:
    """Eq 18 along the last axis (the candidates); a set whose minimum is zero gives nan, not a division error."""
    nu_min = np.min(nu, axis=-1, keepdims=True)
    om_min = np.min(omega, axis=-1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where((nu_min > 0) & (om_min > 0), w_nu * nu / nu_min + w_omega * omega / om_min, np.nan)


def _best(plan: Plan, values: np.ndarray) -> dict[str, Any]:
    i = int(np.nanargmin(values))
    return {"candidate": i, "gains": plan.candidates[i], "value": float(values[i])}


def run_grid(plan: Plan, executor: Executor, sink: Sink, cancelled: Callable[[], bool] = lambda: False) -> dict:
    """Grid sweep (kind grid) or robust study (kind robust): every candidate at every payload (and draw)."""
    runs = _candidate_runs(plan)
    progress = Progress(runs.candidate.size)
    sink.progress(progress)
    _evaluate(plan, runs, executor, sink, progress, cancelled)
    shape = (len(plan.candidates), len(plan.payloads), len(plan.plants))
    nu = runs.scores[:, NU].reshape(shape)
    omega = runs.scores[:, OMEGA].reshape(shape)
    rms = runs.scores[:, RMS_DEG].reshape(shape)
    worst_err = runs.scores[:, MAX_DEG].reshape(shape)
    spec = plan.spec
    # eq 18 within each (payload, draw): candidates on the last axis
    j = np.moveaxis(normalised_j(np.moveaxis(nu, 0, -1), np.moveaxis(omega, 0, -1), spec.w_nu, spec.w_omega), -1, 0)
    sink.set_j({int(i): float(v) for i, v in enumerate(j.ravel())})
    result: dict[str, Any] = {
        "kind": spec.kind,
        "controller": spec.controller,
        "base_gains": _gain_dict(plan),
        "axes": {name: values.tolist() for name, values in plan.axes.items()},
        "payloads_kg": plan.payloads,
        "runs": int(runs.candidate.size),
        "elapsed_s": progress.elapsed_s,
    }
    axis_shape = tuple(len(v) for v in plan.axes.values())
    if spec.kind == "grid":
        per_payload = []
        for p, payload in enumerate(plan.payloads):
            maps = {
                "nu": nu[:, p, 0],
                "omega": omega[:, p, 0],
                "j": j[:, p, 0],
                "rms_error_deg": rms[:, p, 0],
                "max_error_deg": worst_err[:, p, 0],
            }
            per_payload.append(
                {
                    "payload_kg": payload,
                    "maps": {k: v.reshape(axis_shape).tolist() for k, v in maps.items()},
                    "best": {k: _best(plan, maps[k]) for k in ("nu", "omega", "j", "rms_error_deg")},
                }
            )
        result["per_payload"] = per_payload
        result["best_over_payloads"] = _best(plan, np.nanmean(j[:, :, 0], axis=1))
    else:
        mean_j = np.nanmean(j, axis=(1, 2))
        worst_j = np.nanmax(j, axis=(1, 2))
        result["draws"] = [plan.draw_dict(d) for d in range(len(plan.plants))]
        result["candidates"] = [
            {
                "candidate": i,
                "gains": plan.candidates[i],
                "mean_j": float(mean_j[i]),
                "worst_j": float(worst_j[i]),
                "mean_nu": float(np.mean(nu[i])),
                "mean_omega": float(np.mean(omega[i])),
                "mean_rms_error_deg": float(np.mean(rms[i])),
                "worst_rms_error_deg": float(np.max(rms[i])),
                "worst_max_error_deg": float(np.max(worst_err[i])),
            }
            for i in range(len(plan.candidates))
        ]
        result["best_mean"] = _best(plan, mean_j)
        result["best_worst_case"] = _best(plan, worst_j)
        result["best_per_payload"] = [
            {"payload_kg": payload, **_best(plan, np.nanmean(j[:, p, :], axis=1))}
            for p, payload in enumerate(plan.payloads)
        ]
    return result


def _gain_dict(plan: Plan) -> dict[str, float]:
    return {k: float(v) for k, v in plan.controller(plan.base).describe_gains().items()}


def run_optuna(
    plan: Plan,
    executor: Executor,
    sink: Sink,
    cancelled: Callable[[], bool] = lambda: False,
    storage: Any = None,
    study_name: str | None = None,
    resume: list[dict[str, Any]] | None = None,
) -> dict:
    """Ask trials in batches, simulate each batch at every payload as one set of chunks, tell the values.

    objective j: minimise the mean over payloads of w_nu nu/nu_ref + w_omega omega/omega_ref (refs: the base
    gains at that payload). objective nu_omega: minimise the two normalised means, keeping the Pareto front.

    resume: the points an interrupted run of this job stored; its study is loaded, trials it finished are
    kept (from their stored points), trials it had asked but not told are failed and their points dropped,
    and the study goes on to spec.trials.
    """
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    spec = plan.spec
    two = spec.objective == "nu_omega"
    sampler = optuna.samplers.TPESampler(seed=spec.seed, multivariate=True, constant_liar=True)
    study = optuna.create_study(
        storage=storage,
        study_name=study_name,
        directions=["minimize", "minimize"] if two else ["minimize"],
        sampler=sampler,
        load_if_exists=resume is not None,
    )
    distributions: dict[str, optuna.distributions.BaseDistribution] = {
        a.name: optuna.distributions.FloatDistribution(a.low, a.high, log=a.log) for a in spec.gains if a.low < a.high
    }
    fixed_axes = {a.name: a.low for a in spec.gains if a.low == a.high}
    payload_count = len(plan.payloads)
    progress = Progress(plan.runs_total)
    # the reference: base gains at every payload (candidate 0, trial None)
    base_tuned = {a.name: float(getattr(plan.base, a.name)) for a in spec.gains}
    trials_out: list[dict[str, Any]] = []
    first = payload_count
    kept = _resumed(study, resume or [], payload_count, sink) if resume is not None else None
    if kept is not None and kept[0] is not None and kept[1] is not None:
        nu_ref, om_ref, trials_out, first = kept[0], kept[1], kept[2], kept[3]
        progress.done = payload_count + len(trials_out) * payload_count
        sink.progress(progress)
    else:
        sink.progress(progress)
        ref = _Runs(
            np.zeros(payload_count, dtype=np.int64),
            np.arange(payload_count),
            np.zeros(payload_count, dtype=np.int64),
            np.stack([pack(plan.base)] * payload_count),
            [base_tuned],
        )
        _evaluate(plan, ref, executor, sink, progress, cancelled)
        nu_ref, om_ref = ref.scores[:, NU], ref.scores[:, OMEGA]
        if np.any(nu_ref <= 0) or np.any(om_ref <= 0):
            raise ValueError("the reference run has nu or omega of zero; J cannot be normalised")
        sink.set_j({i: float(spec.w_nu + spec.w_omega) for i in range(payload_count)})
    while len(trials_out) < spec.trials:
        batch = min(spec.trials_per_batch, spec.trials - len(trials_out))
        asked = [study.ask(distributions) for _ in range(batch)]
        tuned = [{**fixed_axes, **{k: float(v) for k, v in t.params.items()}} for t in asked]
        candidate = np.repeat(np.arange(batch), payload_count)
        runs = _Runs(
            candidate,
            np.tile(np.arange(payload_count), batch),
            np.zeros(candidate.size, dtype=np.int64),
            np.stack([pack(plan.gains_of(g)) for g in tuned])[candidate],
            tuned,
            trial=np.repeat([t.number for t in asked], payload_count),
            first=first,
        )
        try:
            _evaluate(plan, runs, executor, sink, progress, cancelled)
        except Cancelled:
            for t in asked:
                study.tell(t, state=optuna.trial.TrialState.FAIL)
            raise
        nu = runs.scores[:, NU].reshape(batch, payload_count) / nu_ref
        om = runs.scores[:, OMEGA].reshape(batch, payload_count) / om_ref
        j_runs = spec.w_nu * nu + spec.w_omega * om
        sink.set_j({first + i: float(v) for i, v in enumerate(j_runs.ravel())})
        for b, t in enumerate(asked):
            mean_nu, mean_om, mean_j = float(nu[b].mean()), float(om[b].mean()), float(j_runs[b].mean())
            values = [mean_nu, mean_om] if two else [mean_j]
            if not all(math.isfinite(v) for v in values):
                study.tell(t, state=optuna.trial.TrialState.FAIL)
                continue
            study.tell(t, values)
            trials_out.append(
                {
                    "trial": t.number,
                    "gains": tuned[b],
                    "nu_norm": mean_nu,
                    "omega_norm": mean_om,
                    "j": mean_j,
                    "rms_error_deg": float(runs.scores[b * payload_count : (b + 1) * payload_count, RMS_DEG].mean()),
                }
            )
        first += candidate.size
    by_number = {t["trial"]: t for t in trials_out}
    result: dict[str, Any] = {
        "kind": "optuna",
        "controller": spec.controller,
        "objective": spec.objective,
        "base_gains": _gain_dict(plan),
        "reference": {"gains": base_tuned, "nu": nu_ref.tolist(), "omega": om_ref.tolist()},
        "payloads_kg": plan.payloads,
        "study_name": study.study_name,
        "trials": trials_out,
        "runs": progress.done,
        "elapsed_s": progress.elapsed_s,
    }
    reference_j = spec.w_nu + spec.w_omega  # the base gains' J: each normalised figure is 1 there
    if two:
        result["pareto"] = sorted(
            (by_number[t.number] for t in study.best_trials if t.number in by_number), key=lambda t: t["nu_norm"]
        )
        # better than the base gains: no worse in nu and omega, better in one
        beats = [
            t
            for t in result["pareto"]
            if t["nu_norm"] <= 1.0 and t["omega_norm"] <= 1.0 and (t["nu_norm"] < 1.0 or t["omega_norm"] < 1.0)
        ]
        result["beats_base_gains"] = bool(beats)
        if not beats:
            result["note"] = (
                f"no trial of {len(trials_out)} beat the base gains (nu and omega 1.0 there, normalised): "
                "every trial is worse in nu or in omega; keep the base gains"
            )
    else:
        best = by_number[study.best_trial.number]
        result["best"] = best
        result["beats_base_gains"] = bool(best["j"] < reference_j)
        if not result["beats_base_gains"]:
            result["note"] = (
                f"no trial of {len(trials_out)} beat the base gains: the best trial's J is {best['j']:.4g}, "
                f"the base gains' {reference_j:.4g}; keep the base gains"
            )
    return result


def _resumed(
    study: Any, points: list[dict[str, Any]], payload_count: int, sink: Sink
) -> tuple[np.ndarray | None, np.ndarray | None, list[dict[str, Any]], int]:
    """From an interrupted run's points and its study: (nu_ref, omega_ref, finished trials, next index).
    Trials the study holds as running (asked, never told: the process died) are failed; the points of
    trials that did not complete are dropped, so each kept trial has all its payloads. Without all the
    reference runs, nothing is kept (nu_ref None) and the job starts over in the same study."""
    import optuna

    payloads = sorted({p["payload_kg"] for p in points if p["trial"] is None})
    ref = sorted((p for p in points if p["trial"] is None), key=lambda p: p["idx"])
    states = {t.number: t for t in study.get_trials(deepcopy=False)}
    for trial in states.values():
        if trial.state == optuna.trial.TrialState.RUNNING:
            study.tell(trial.number, state=optuna.trial.TrialState.FAIL)
    complete = {n for n, t in states.items() if t.state == optuna.trial.TrialState.COMPLETE}
    if len(ref) != payload_count or len(payloads) != payload_count or any(p["nu"] is None for p in ref):
        # interrupted before its reference was stored: no trial was asked yet, so it starts over
        sink.drop([p["idx"] for p in points])
        return None, None, [], payload_count
    nu_ref = np.array([p["nu"] for p in ref])
    om_ref = np.array([p["omega"] for p in ref])
    by_trial: dict[int, list[dict[str, Any]]] = {}
    for p in points:
        if p["trial"] is not None:
            by_trial.setdefault(int(p["trial"]), []).append(p)
    trials_out: list[dict[str, Any]] = []
    drop: list[int] = []
    for number, rows in sorted(by_trial.items()):
        if number not in complete or len(rows) != payload_count:
            drop += [p["idx"] for p in rows]
            continue
        rows.sort(key=lambda p: p["idx"])
        nu = np.array([p["nu"] for p in rows]) / nu_ref
        om = np.array([p["omega"] for p in rows]) / om_ref
        trials_out.append(
            {
                "trial": number,
                "gains": rows[0]["gains"],
                "nu_norm": float(nu.mean()),
                "omega_norm": float(om.mean()),
                "j": float(np.mean([p["j"] for p in rows])),
                "rms_error_deg": float(np.mean([p["rms_error_deg"] for p in rows])),
            }
        )
    sink.drop(drop)
    dropped = set(drop)
    return nu_ref, om_ref, trials_out, max(p["idx"] for p in points if p["idx"] not in dropped) + 1


def run(
    plan: Plan,
    executor: Executor,
    sink: Sink | None = None,
    cancelled: Callable[[], bool] = lambda: False,
    storage: Any = None,
    study_name: str | None = None,
    resume: list[dict[str, Any]] | None = None,
) -> dict:
    sink = sink or NullSink()
    if plan.spec.kind == "optuna":
        return run_optuna(plan, executor, sink, cancelled, storage, study_name, resume)
    if resume is not None:
        raise ValueError("only an Optuna job resumes")
    return run_grid(plan, executor, sink, cancelled)
