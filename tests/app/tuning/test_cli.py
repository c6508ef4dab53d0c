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


def test_progress_on_stderr_and_every_point_in_a_csv(db_url, tmp_path):
    import csv

    path = tmp_path / "points.csv"
    out = tune(
        "--controller", "pid", "--gain", "k_p=1:2:3", "--gain", "k_i=1:3:3", "--payloads", "11,34",
        "--trajectory-json", json.dumps(SHORT), "--database-url", db_url, "--csv", str(path), "--json",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    job = json.loads(out.stdout)
    assert job["csv"] == str(path) and "points" not in job
    # not a terminal: plain lines, no carriage returns; the last one is the whole job
    lines = [line for line in out.stderr.splitlines() if line.startswith(f"job {job['id']}: ")]
    assert lines and "\r" not in out.stderr, out.stderr
    assert lines[0].startswith(f"job {job['id']}: 0/18 runs (0 %)")
    assert lines[-1].startswith(f"job {job['id']}: 18/18 runs (100 %), ") and "runs/s, 0:00 left" in lines[-1]
    with path.open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 18
    assert list(rows[0])[:6] == ["idx", "candidate", "trial", "gain_k_i", "gain_k_p", "payload_kg"]
    stored = {(float(r["gain_k_p"]), float(r["gain_k_i"]), float(r["payload_kg"])): float(r["j"]) for r in rows}
    engine = create_engine(db_url)
    with engine.connect() as c:
        points = c.execute(text("select gains, payload_kg, j from tuning_points")).all()
    engine.dispose()
    for gains, payload, j in points:
        g = json.loads(gains)
        assert stored[(g["k_p"], g["k_i"], payload)] == j  # repr round-trips the float exactly


def test_a_csv_path_that_cannot_be_written_exits_2_before_the_job(db_url, tmp_path):
    out = tune(
        "--controller", "pid", "--gain", "k_p=1:2", "--database-url", db_url, "--csv", str(tmp_path / "no/x.csv")
    )
    assert out.returncode == 2 and "--csv" in out.stderr, out.stderr
    engine = create_engine(db_url)
    with engine.connect() as c:
        has_table = c.execute(text("select count(*) from sqlite_master where name='tuning_jobs'")).scalar()
        assert not has_table or c.execute(text("select count(*) from tuning_jobs")).scalar() == 0
    engine.dispose()


def test_the_progress_bar_is_redrawn_in_place_on_a_terminal():
    import io

    from app.tuning.cli import ProgressPrinter
    from app.tuning.evaluation import Progress

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    now = [0.0]
    stream = Terminal()
    printer = ProgressPrinter(stream, 7, clock=lambda: now[0])
    progress = Progress(total=200, started=-10.0)  # 10 s in (monotonic clock of the job)
    progress.done = 50
    printer(7, progress)
    now[0] = 0.05
    progress.done = 60
    printer(7, progress)  # within 0.1 s of the last draw: skipped
    now[0] = 0.2
    progress.done = 200
    printer(7, progress)
    printer.end()
    text_out = stream.getvalue()
    draws = text_out.split("\r")[1:]
    assert len(draws) == 2 and text_out.endswith("\n")
    assert draws[0].startswith("[#######.....................] job 7: 50/200 runs (25 %), ")
    assert draws[1].startswith("[############################] job 7: 200/200 runs (100 %), ")
    assert "left" in draws[0] and "runs/s" in draws[0]
