"""Tuning jobs against independent oracles: the report's Fig 5 grid, eq 18 recomputed from the stored
points, Pareto dominance checked pair by pair."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from sqlalchemy import func, select

from app.db.tuning import TuningJob, TuningPoint
from app.report.study import fuzzy_grid
from app.schemas.tuning import TuningSpec
from app.services.errors import Invalid
from app.tuning import evaluation
from app.tuning.runner import execute, submit
from app.tuning.spec import MAX_RUNS, plan
from app.tuning.work import LocalExecutor
from pamcore.metrics import combined_score
from tests.app.tuning.conftest import SHORT


def fuzzy_spec(**kw) -> TuningSpec:
    base = {
        "controller": "fuzzy",
        "gains": [
            {"name": "g1", "low": 0.3, "high": 0.9, "points": 3},
            {"name": "h", "low": 0.35, "high": 1.25, "points": 3},
        ],
        "fixed_gains": {"g2": 0.6},
        "payloads_kg": [23.0],
    }
    return TuningSpec.model_validate({**base, **kw})


def test_grid_job_equals_the_report_grid_and_stores_every_point(store, db_url, sessions):
    spec = fuzzy_spec()
    job_id, checked = submit(store, "tester", spec)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    job = store.get(job_id, with_points=True)
    grid = fuzzy_grid("paper-sim", checked.axes["g1"], checked.axes["h"])
    maps = job["result"]["per_payload"][0]["maps"]
    np.testing.assert_allclose(maps["nu"], grid.nu, rtol=1e-9)
    np.testing.assert_allclose(maps["omega"], grid.omega, rtol=1e-9)
    np.testing.assert_allclose(maps["j"], grid.j, rtol=1e-9)
    best = job["result"]["per_payload"][0]["best"]["j"]["gains"]
    assert (best["g1"], best["h"]) == grid.best("j")
    points = job["points"]
    assert len(points) == 9 and job["progress"]["points_done"] == 9
    assert [p["gains"] for p in points] == [
        {"g1": a, "h": b} for a, b in itertools.product([0.3, 0.6, 0.9], [0.35, 0.8, 1.25])
    ]
    np.testing.assert_allclose([p["j"] for p in points], grid.j.ravel(), rtol=1e-9)
    np.testing.assert_allclose([p["rms_error_deg"] for p in points], grid.rms_error_deg.ravel(), rtol=1e-9)
    assert all(p["plant"] is None and p["payload_kg"] == 23.0 for p in points)


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"gains": [{"name": "k_p", "low": 1, "high": 2}]}, "gains.0.name", "not a gain of fuzzy"),
        ({"gains": [{"name": "g1", "low": 0.0, "high": 2}]}, "gains.0", "outside the gain's own bounds"),
        ({"gains": [{"name": "h", "low": 1, "high": 6}]}, "gains.0", "outside the gain's own bounds"),
        ({"gains": [{"name": "max_union", "low": 0, "high": 1}]}, "gains.0.name", "switch"),
        ({"fixed_gains": {"g2": 99.0}}, "fixed_gains.g2", "outside"),
        (
            {
                "gains": [
                    {"name": "g1", "low": 0.1, "high": 1, "points": 150},
                    {"name": "h", "low": 0.1, "high": 1, "points": 150},
                ]
            },
            "gains",
            f"at most {MAX_RUNS}",
        ),
        ({"kind": "robust", "draws": 1000, "payloads_kg": [11, 23, 34]}, "gains", "runs"),
        ({"kind": "robust", "perturbation": {"friction_scale": [0.1, 1.0]}}, "perturbation.friction_scale", "bounds"),
    ],
)
def test_bad_specs_are_refused_before_anything_is_stored(store, sessions, change, field, words):
    with pytest.raises(Invalid) as info:
        submit(store, "tester", fuzzy_spec(**change))
    assert info.value.field == field and words in info.value.reason
    with sessions() as s:
        assert s.scalar(select(func.count()).select_from(TuningJob)) == 0


@pytest.mark.parametrize(
    "change",
    [
        {"gains": [{"name": "g1", "low": float("nan"), "high": 1.0}]},
        {"gains": [{"name": "g1", "low": 0.9, "high": 0.3}]},
        {"gains": []},
        {"gains": [{"name": "g1", "low": 0.3, "high": 1.0}, {"name": "g1", "low": 0.3, "high": 1.0}]},
        {"payloads_kg": [60.0]},
        {"fixed_gains": {"g1": 0.5}},
    ],
)
def test_malformed_specs_fail_validation(change):
    with pytest.raises(ValueError):
        fuzzy_spec(**change)


def test_robust_study_scores_mean_and_worst_case_by_eq18_per_draw(store, db_url):
    spec = fuzzy_spec(
        kind="robust",
        gains=[
            {"name": "g1", "low": 0.3, "high": 0.9, "points": 2},
            {"name": "h", "low": 0.5, "high": 1.0, "points": 2},
        ],
        payloads_kg=[11.0, 34.0],
        draws=3,
        trajectory=SHORT,
        seed=5,
    )
    job_id, checked = submit(store, "tester", spec)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    job = store.get(job_id, with_points=True)
    points = job["points"]
    assert len(points) == 4 * 2 * 3
    draws = {p["draw"]: p["plant"] for p in points}
    assert len(draws) == 3 and len({tuple(v.values()) for v in draws.values()}) == 3
    # the oracle: eq 18 with pamcore.metrics over the four candidates of each (payload, draw)
    j = np.empty((4, 2, 3))
    for (pi, payload), d in itertools.product(enumerate([11.0, 34.0]), range(3)):
        group = sorted(
            (p for p in points if p["payload_kg"] == payload and p["draw"] == d), key=lambda p: p["candidate"]
        )
        j[:, pi, d] = combined_score(np.array([p["nu"] for p in group]), np.array([p["omega"] for p in group]))
        np.testing.assert_allclose([p["j"] for p in group], j[:, pi, d], rtol=1e-12)
    candidates = job["result"]["candidates"]
    np.testing.assert_allclose([c["mean_j"] for c in candidates], j.mean(axis=(1, 2)), rtol=1e-12)
    np.testing.assert_allclose([c["worst_j"] for c in candidates], j.max(axis=(1, 2)), rtol=1e-12)
    assert job["result"]["best_mean"]["candidate"] == int(np.argmin(j.mean(axis=(1, 2))))
    assert job["result"]["best_worst_case"]["candidate"] == int(np.argmin(j.max(axis=(1, 2))))
    # the plant draws matter: the same gains score differently on different draws
    assert np.ptp([p["nu"] for p in points if p["candidate"] == 0 and p["payload_kg"] == 11.0]) > 0


def test_optuna_j_study_lives_in_the_database_and_its_best_is_the_stored_minimum(store, db_url, sessions):
    import optuna

    spec = fuzzy_spec(kind="optuna", trials=6, trials_per_batch=3, payloads_kg=[11.0, 34.0], trajectory=SHORT, seed=3)
    job_id, checked = submit(store, "tester", spec)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    job = store.get(job_id, with_points=True)
    result = job["result"]
    study = optuna.load_study(study_name=result["study_name"], storage=db_url)
    assert len(study.trials) == 6 and study.best_trial.number == result["best"]["trial"]
    points = job["points"]
    assert len(points) == 2 + 6 * 2  # the reference at the base gains, then each trial at each payload
    ref = {p["payload_kg"]: p for p in points if p["trial"] is None}
    by_trial: dict[int, list[float]] = {}
    for p in points:
        if p["trial"] is not None:
            r = ref[p["payload_kg"]]
            j = 0.25 * p["nu"] / r["nu"] + 0.75 * p["omega"] / r["omega"]
            assert p["j"] == pytest.approx(j, rel=1e-12)
            by_trial.setdefault(p["trial"], []).append(j)
    means = {t: float(np.mean(v)) for t, v in by_trial.items()}
    assert result["best"]["trial"] == min(means, key=means.__getitem__)
    assert result["best"]["j"] == pytest.approx(min(means.values()), rel=1e-12)
    assert all(g1 <= 0.9 and g1 >= 0.3 for g1 in (t["gains"]["g1"] for t in result["trials"]))


def test_optuna_two_objectives_keep_exactly_the_non_dominated_trials(store, db_url):
    spec = fuzzy_spec(kind="optuna", objective="nu_omega", trials=8, trials_per_batch=4, trajectory=SHORT)
    job_id, checked = submit(store, "tester", spec)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    result = store.get(job_id)["result"]
    pts = [(t["nu_norm"], t["omega_norm"], t["trial"]) for t in result["trials"]]

    def dominated(a, b):  # b dominates a
        return b[0] <= a[0] and b[1] <= a[1] and (b[0] < a[0] or b[1] < a[1])

    front = {a[2] for a in pts if not any(dominated(a, b) for b in pts)}
    assert {t["trial"] for t in result["pareto"]} == front


def test_a_cancelled_job_keeps_the_points_it_had(store, db_url, sessions):
    spec = fuzzy_spec(trajectory=SHORT)
    job_id, checked = submit(store, "tester", spec)
    calls = {"n": 0}

    def cancelled() -> bool:
        calls["n"] += 1
        return calls["n"] > 2  # after two chunks

    class TwoAtATime(LocalExecutor):
        pass

    original = evaluation.chunk_size
    evaluation.chunk_size = lambda runs, workers: 2  # type: ignore[assignment]
    try:
        assert execute(store, job_id, checked, TwoAtATime(), db_url, cancelled) == "cancelled"
    finally:
        evaluation.chunk_size = original
    job = store.get(job_id, with_points=True)
    assert job["status"] == "cancelled" and len(job["points"]) == 4 and job["progress"]["points_done"] == 4
    assert store.mark_interrupted() == []


def test_a_restart_marks_unfinished_jobs_interrupted(store, sessions):
    first, _ = submit(store, "tester", fuzzy_spec())
    second, _ = submit(store, "tester", fuzzy_spec())
    store.start(second)
    store.add_points(
        second,
        [
            {
                "idx": 0,
                "candidate": 0,
                "trial": None,
                "gains": {"g1": 0.3},
                "payload_kg": 23.0,
                "draw": None,
                "plant": None,
                "nu": 0.1,
                "omega": 2.0,
                "j": None,
                "rms_error_deg": 3.0,
                "max_error_deg": float("nan"),
            }
        ],
        0.5,
    )
    assert sorted(store.mark_interrupted()) == [first, second]
    job = store.get(second, with_points=True)
    assert (
        job["status"] == "interrupted" and job["points"][0]["nu"] == 0.1 and job["points"][0]["max_error_deg"] is None
    )
    with sessions() as s:
        assert s.scalar(select(func.count()).select_from(TuningPoint)) == 1


def test_plan_counts_runs():
    assert plan(fuzzy_spec(kind="robust", draws=4, payloads_kg=[11, 23])).runs_total == 9 * 2 * 4
    assert plan(fuzzy_spec(kind="optuna", trials=10, payloads_kg=[11, 23])).runs_total == 11 * 2


@pytest.mark.parametrize("controller", ["fuzzy", "pid"])
def test_a_schedule_tuned_at_11_23_45_kg_does_at_least_as_well_at_34_kg_as_the_best_fixed_gains(controller):
    from app.tuning.bench import schedule_vs_fixed

    out = schedule_vs_fixed(controller, side=5)
    assert out["j_scheduled"] <= out["j_best_fixed"], out
