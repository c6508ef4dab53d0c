"""The Optuna job: a study over the controller's gains, each trial scored at every payload of the plan and
its J normalised by the runs at the base gains (app/tuning/jobs.py explains why); an interrupted study
resumes from its stored points."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from app.tuning.evaluation import Cancelled, Progress, Runs, Sink, evaluate, gain_dict
from app.tuning.spec import Plan
from app.tuning.work import Executor
from pamcore.batch import NU, OMEGA, RMS_DEG
from pamcore.controllers.gains import pack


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
        ref = Runs(
            np.zeros(payload_count, dtype=np.int64),
            np.arange(payload_count),
            np.zeros(payload_count, dtype=np.int64),
            np.stack([pack(plan.base)] * payload_count),
            [base_tuned],
        )
        evaluate(plan, ref, executor, sink, progress, cancelled)
        nu_ref, om_ref = ref.scores[:, NU], ref.scores[:, OMEGA]
        if np.any(nu_ref <= 0) or np.any(om_ref <= 0):
            raise ValueError("the reference run has nu or omega of zero; J cannot be normalised")
        sink.set_j({i: float(spec.w_nu + spec.w_omega) for i in range(payload_count)})
    while len(trials_out) < spec.trials:
        batch = min(spec.trials_per_batch, spec.trials - len(trials_out))
        asked = [study.ask(distributions) for _ in range(batch)]
        tuned = [{**fixed_axes, **{k: float(v) for k, v in t.params.items()}} for t in asked]
        candidate = np.repeat(np.arange(batch), payload_count)
        runs = Runs(
            candidate,
            np.tile(np.arange(payload_count), batch),
            np.zeros(candidate.size, dtype=np.int64),
            np.stack([pack(plan.gains_of(g)) for g in tuned])[candidate],
            tuned,
            trial=np.repeat([t.number for t in asked], payload_count),
            first=first,
        )
        try:
            evaluate(plan, runs, executor, sink, progress, cancelled)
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
        "base_gains": gain_dict(plan),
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
