"""Jobs, points and the Optuna study in PostgreSQL (skipped where there is no server)."""

from __future__ import annotations

import optuna
import pytest

from app.db.engine import make_engine, migrate, session_factory
from app.schemas.tuning import TuningSpec
from app.tuning.runner import execute, submit
from app.tuning.store import TuningStore
from app.tuning.work import LocalExecutor
from tests.app.conftest import _postgres_database
from tests.app.tuning.conftest import SHORT


def test_an_optuna_job_on_postgresql():
    url = _postgres_database()
    if url is None:
        pytest.skip("no PostgreSQL here: set PAMLAB_TEST_POSTGRES_URL")
    migrate(url)
    engine = make_engine(url)
    try:
        store = TuningStore(session_factory(engine))
        spec = TuningSpec.model_validate(
            {
                "kind": "optuna",
                "controller": "pid",
                "gains": [{"name": "k_p", "low": 0.5, "high": 3.0}],
                "trials": 4,
                "trials_per_batch": 2,
                "trajectory": SHORT,
            }
        )
        job_id, checked = submit(store, "tester", spec)
        assert execute(store, job_id, checked, LocalExecutor(), url) == "completed"
        job = store.get(job_id, with_points=True)
        assert len(job["points"]) == 5
        study = optuna.load_study(study_name=job["result"]["study_name"], storage=url)
        assert len(study.trials) == 4 and study.best_value == pytest.approx(job["result"]["best"]["j"])
        migrate(url)  # pamlab's migrations still run beside Optuna's tables
    finally:
        engine.dispose()
