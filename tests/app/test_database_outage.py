"""The service on an SQLite database whose filesystem fills up mid-run: commands are acknowledged and
recorded once it is back, or refused with 503 before they reach the loop; never a bare 500; health says so;
an e-stop's run end is stored when the disk has room again."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.app.conftest import Server, start_server, stop_server
from tests.support.wait import wait_for

# the paper's 5-s lift under FF + PID rings around its ramp at up to 57 deg/s (issue 23): admission refuses
# it (docs/admission.md); an 8-s lift and return stay within the 30-deg/s limit
RUN = {"payload_kg": 23, "controller": "ff+pid", "trajectory": {"kind": "lift-hold-return", "lift_s": 8, "return_s": 8}}


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 24-MiB tmpfs of its own (root only: CI and the developers' machines run as root)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=24m", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(disk: Path) -> Path:
    filler = disk / "filler"
    with filler.open("wb") as out, contextlib.suppress(OSError):
        while True:
            out.write(b"\0" * 65536)
            out.flush()
    return filler


@pytest.fixture
def server_on_small_disk(small_disk: Path, tmp_path: Path) -> Iterator[tuple[Server, Path]]:
    srv = start_server(f"sqlite:///{small_disk / 'pamlab.db'}", tmp_path / "serve.log")
    yield srv, small_disk
    stop_server(srv)


def test_commands_during_a_full_disk_are_refused_or_recorded_and_the_estopped_run_is_stored(
    server_on_small_disk: tuple[Server, Path],
) -> None:
    server, disk = server_on_small_disk
    operator = server.client(server.token())
    run_id = operator.post("/api/runs", json=RUN).json()["id"]
    wait_for(lambda: operator.get(f"/api/runs/{run_id}").json()["status"] == "running", 10.0)
    seq_before = operator.get("/api/status").json()["seq"]
    filler = _fill(disk)
    try:
        health = wait_for(lambda: (r := httpx.get(f"{server.url}/api/health")).status_code == 503 and r.json(), 10.0)
        assert not health["parts"]["database"]["ok"]
        assert "full" in health["parts"]["database"]["reason"]
        answers = []
        for k in range(13):
            r = operator.patch("/api/controller/gains", json={"gains": {"k_p": 1.0 + 0.01 * k}})
            answers.append(r.status_code)
            assert r.status_code in (200, 503), (r.status_code, r.text)
            if r.status_code == 503:
                assert "database" in r.json()["detail"]
        applied = answers.count(200)
        assert operator.get("/api/status").json()["seq"] - seq_before == applied
        assert operator.post("/api/estop").status_code == 200
        wait_for(lambda: operator.get("/api/status").json()["state"] == "ESTOP", 5.0)
    finally:
        filler.unlink()
    # the disk has room again: everything waiting is stored, nothing applied is unrecorded
    run = wait_for(lambda: (r := operator.get(f"/api/runs/{run_id}").json())["status"] != "running" and r, 30.0)
    assert run["status"] in ("aborted", "stopped"), run
    assert "stop" in (run["status_reason"] or "").lower(), run
    assert run["sample_count"] == run["end_tick"] - run["start_tick"] + 1 > 100, run  # every sample
    wait_for(lambda: httpx.get(f"{server.url}/api/health").status_code == 200, 15.0)

    def gain_rows() -> list[dict]:
        entries = operator.get("/api/audit", params={"limit": 200}).json()
        return [e for e in entries if e["action"] == "set_gains" and e["outcome"] == "applied"]

    wait_for(lambda: len(gain_rows()) == applied, 15.0)
    events = operator.get(f"/api/runs/{run_id}").json()["events"]
    assert [e["data"]["reason"] for e in events if e["kind"] == "run_ended"] == ["e-stop"], events
    assert os.path.exists(disk / "pamlab.db")
