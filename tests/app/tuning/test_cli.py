"""`pamlab tune`: a job from the command line, stored; bad specs exit with code 2 and store nothing."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from sqlalchemy import create_engine, text

from tests.app.tuning.conftest import SHORT


def tune(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", "tune", *args], capture_output=True, text=True, timeout=300)


def test_a_grid_job_from_the_command_line(db_url):
    out = tune(
        "--controller", "pid", "--gain", "k_p=1:2:2", "--gain", "k_i=1:3:2", "--payloads", "11,34",
        "--trajectory-json", json.dumps(SHORT), "--database-url", db_url, "--points", "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    job = json.loads(out.stdout)
    assert job["status"] == "completed" and job["operator"] == "cli" and len(job["points"]) == 8
    assert {p["payload_kg"] for p in job["points"]} == {11.0, 34.0}
    # the best fixed gains over both payloads: the lowest mean J, recomputed from the stored points
    mean_j: dict[tuple, list[float]] = {}
    for p in job["points"]:
        mean_j.setdefault(tuple(sorted(p["gains"].items())), []).append(p["j"])
    best = min(mean_j, key=lambda k: sum(mean_j[k]) / 2)
    assert tuple(sorted(job["result"]["best_over_payloads"]["gains"].items())) == best
    engine = create_engine(db_url)
    with engine.connect() as c:
        assert c.execute(text("select count(*) from tuning_points")).scalar() == 8
    engine.dispose()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--gain", "k_x=1:2"], "not a gain of pid"),
        (["--gain", "k_p=1:80"], "own bounds"),
        (["--gain", "k_p=nan:2"], "not finite"),
        (["--gain", "k_p=1:2:300"], "points"),
        (["--gain", "k_p=1:2", "--payloads", "70"], "payloads_kg"),
    ],
)
def test_bad_specs_exit_2_and_store_nothing(db_url, args, words):
    out = tune("--controller", "pid", *args, "--database-url", db_url)
    assert out.returncode == 2 and words in out.stderr, out.stderr
    engine = create_engine(db_url)
    with engine.connect() as c:
        has_table = c.execute(text("select count(*) from sqlite_master where name='tuning_jobs'")).scalar()
        assert not has_table or c.execute(text("select count(*) from tuning_jobs")).scalar() == 0
    engine.dispose()
