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

from collections.abc import Callable
from typing import Any

import numpy as np

from app.tuning.evaluation import NullSink, Progress, Runs, Sink, evaluate, gain_dict, normalised_j
from app.tuning.optuna_job import run_optuna
from app.tuning.spec import Plan
from app.tuning.work import Executor
from pamcore.batch import MAX_DEG, NU, OMEGA, RMS_DEG
from pamcore.controllers.gains import pack


def _candidate_runs(plan: Plan) -> Runs:
    c_count, p_count, d_count = len(plan.candidates), len(plan.payloads), len(plan.plants)
    c, p, d = np.meshgrid(np.arange(c_count), np.arange(p_count), np.arange(d_count), indexing="ij")
    rows = np.stack([pack(plan.gains_of(t)) for t in plan.candidates])
    return Runs(c.ravel(), p.ravel(), d.ravel(), rows[c.ravel()], plan.candidates)


def _best(plan: Plan, values: np.ndarray) -> dict[str, Any]:
    i = int(np.nanargmin(values))
    return {"candidate": i, "gains": plan.candidates[i], "value": float(values[i])}


def run_grid(plan: Plan, executor: Executor, sink: Sink, cancelled: Callable[[], bool] = lambda: False) -> dict:
    """Grid sweep (kind grid) or robust study (kind robust): every candidate at every payload (and draw)."""
    runs = _candidate_runs(plan)
    progress = Progress(runs.candidate.size)
    sink.progress(progress)
    evaluate(plan, runs, executor, sink, progress, cancelled)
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
        "base_gains": gain_dict(plan),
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
