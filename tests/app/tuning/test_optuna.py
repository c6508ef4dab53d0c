"""Optuna studies in pamlab's database open with Optuna itself (its own version table), an interrupted
study goes on where it stopped, and a study in which no trial beats the base gains says so."""

from __future__ import annotations

import numpy as np
import optuna
import pytest
from sqlalchemy import create_engine, inspect, select, text

from app.auth import Principal
from app.db.engine import migrate
from app.db.models import AuditEntry
from app.schemas.tuning import TuningSpec
from app.services.audit import AuditLog
from app.services.errors import Conflict, NotFound
from app.services.tuning import TuningService
from app.tuning.cluster import ClusterConfig
from app.tuning.runner import execute, submit
from app.tuning.work import LocalExecutor
from tests.app.tuning.conftest import SHORT

SPEC = {
    "kind": "optuna",
    "controller": "pid",
    "gains": [{"name": "k_p", "low": 0.5, "high": 3.0}, {"name": "k_i", "low": 0.5, "high": 5.0}],
    "payloads_kg": [11.0, 34.0],
    "trajectory": SHORT,
    "trials": 6,
    "trials_per_batch": 2,
    "seed": 5,
}


class Died(BaseException):
    """The job's process dying mid-job: not an Exception, so nothing in the job catches it."""


class DiesAfter(LocalExecutor):
    def __init__(self, chunks: int) -> None:
        super().__init__()
        self.left = chunks

    def run(self, chunks, done, cancelled):  # type: ignore[no-untyped-def]
        def counted(chunk, scores):  # type: ignore[no-untyped-def]
            if self.left == 0:
                raise Died
            self.left -= 1
            done(chunk, scores)

        return super().run(chunks, counted, cancelled)


def test_a_study_opens_with_plain_optuna_and_an_old_database_is_adopted(db_url, sessions, store):
    # a database as pamlab left it before: its revision in alembic_version, Optuna's tables beside it
    engine = create_engine(db_url)
    with engine.begin() as c:
        head = c.execute(text("SELECT version_num FROM pamlab_alembic_version")).scalar_one()
        c.execute(text("DROP TABLE pamlab_alembic_version"))
        c.execute(text("CREATE TABLE alembic_version (version_num VARCHAR(32) NOT NULL PRIMARY KEY)"))
        c.execute(text("INSERT INTO alembic_version VALUES (:v)"), {"v": head})
    optuna.storages.RDBStorage(db_url, skip_compatibility_check=True)  # the old way in
    with pytest.raises(RuntimeError, match="no longer compatible"):
        optuna.storages.RDBStorage(db_url)  # the refusal
    migrate(db_url)
    with engine.connect() as c:
        assert c.execute(text("SELECT version_num FROM pamlab_alembic_version")).scalar_one() == head
        assert "alembic_version" in inspect(c).get_table_names()
    engine.dispose()
    spec = TuningSpec.model_validate({**SPEC, "trials": 2})
    job_id, checked = submit(store, "tester", spec)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    study = optuna.load_study(study_name=f"pamlab-tuning-{job_id}", storage=db_url)
    assert len(study.trials) == 2
    migrate(db_url)  # and pamlab's migrations still run beside Optuna's stamp


def test_an_interrupted_study_goes_on_with_its_finished_trials(db_url, sessions, store):
    spec = TuningSpec.model_validate(SPEC)
    job_id, checked = submit(store, "tester", spec)
    # one run a chunk: the reference (2), trials 0-1 (4), then it dies halfway through trials 2-3
    with pytest.raises(Died):
        execute(store, job_id, checked, DiesAfter(2 + 4 + 2), db_url)
    before = store.get(job_id, with_points=True)
    assert before["status"] == "running"
    assert store.mark_interrupted() == [job_id]
    study = optuna.load_study(study_name=f"pamlab-tuning-{job_id}", storage=db_url)
    states = [t.state for t in study.trials]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 2 and states.count(optuna.trial.TrialState.RUNNING) == 2
    finished = {t.number: t.params for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE}

    store.requeue(job_id)
    assert execute(store, job_id, checked, LocalExecutor(), db_url, resume=True) == "completed"
    job = store.get(job_id, with_points=True)
    result = job["result"]
    assert len(result["trials"]) == 6 and job["progress"]["points_done"] == len(job["points"]) == 2 + 6 * 2
    kept = {t["trial"]: t["gains"] for t in result["trials"] if t["trial"] in finished}
    assert kept == finished  # the trials of the first go, as they were
    study = optuna.load_study(study_name=f"pamlab-tuning-{job_id}", storage=db_url)
    states = [t.state for t in study.trials]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 6 and states.count(optuna.trial.TrialState.FAIL) == 2
    # every kept trial has all its payloads; the best is the stored minimum of mean J
    by_trial: dict[int, list[float]] = {}
    for p in job["points"]:
        if p["trial"] is not None:
            by_trial.setdefault(p["trial"], []).append(p["j"])
    assert all(len(v) == 2 for v in by_trial.values()) and len(by_trial) == 6
    means = {t: float(np.mean(v)) for t, v in by_trial.items()}
    assert result["best"]["trial"] == min(means, key=means.__getitem__)
    assert study.best_trial.number == result["best"]["trial"]


def test_the_result_says_when_no_trial_beats_the_base_gains(db_url, sessions, store):
    # k_p 0.05-0.15 with the default k_i 2.5: far weaker than the default k_p 1.4
    weak = TuningSpec.model_validate({**SPEC, "gains": [{"name": "k_p", "low": 0.05, "high": 0.15}], "trials": 3})
    job_id, checked = submit(store, "tester", weak)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    result = store.get(job_id)["result"]
    assert result["best"]["j"] > 1.0 and result["beats_base_gains"] is False
    assert "no trial of 3 beat the base gains" in result["note"]
    good = TuningSpec.model_validate({**SPEC, "trials": 4})
    job_id, checked = submit(store, "tester", good)
    assert execute(store, job_id, checked, LocalExecutor(), db_url) == "completed"
    result = store.get(job_id)["result"]
    assert result["best"]["j"] < 1.0 and result["beats_base_gains"] is True and "note" not in result


def test_resume_is_for_interrupted_optuna_jobs_and_is_audited(db_url, sessions, store):
    audit = AuditLog(sessions)
    service = TuningService(sessions, db_url, broadcast=lambda m: None, config=ClusterConfig(workers=0), audit=audit)
    user = Principal("tina", "operator")
    grid = TuningSpec.model_validate(
        {"controller": "pid", "gains": [{"name": "k_p", "low": 1, "high": 2, "points": 2}], "trajectory": SHORT}
    )
    grid_id, _ = submit(store, "tester", grid)
    optuna_id, _ = submit(store, "tester", TuningSpec.model_validate(SPEC))
    with pytest.raises(Conflict, match="only an interrupted job resumes"):
        service.resume(user, optuna_id)  # queued, not interrupted
    store.mark_interrupted()
    with pytest.raises(Conflict, match="only an Optuna job resumes"):
        service.resume(user, grid_id)
    with pytest.raises(NotFound):
        service.resume(user, 999)
    assert store.get(optuna_id)["status"] == "interrupted"
    store.start(optuna_id, f"pamlab-tuning-{optuna_id}")  # it had started, and so has a study
    store.mark_interrupted()
    assert service.resume(user, optuna_id)["status"] == "queued"
    with sessions() as s:
        rows = [(a.action, a.outcome, a.request) for a in s.scalars(select(AuditEntry).order_by(AuditEntry.id))]
    assert rows == [
        ("tuning_resume", "refused", {"job_id": optuna_id}),
        ("tuning_resume", "refused", {"job_id": grid_id}),
        ("tuning_resume", "refused", {"job_id": 999}),
        ("tuning_resume", "applied", {"job_id": optuna_id}),
    ]
