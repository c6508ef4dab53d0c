"""POST /api/move and a run started from where the arm is, through a real `pamlab serve` on the simulated rig
(issue 19, 38): admitted, audited, refused with the field and the reason."""

from __future__ import annotations

import time

import httpx
import pytest

from tests.app.conftest import Server
from tests.support.wait import run_ended

STEPS = {
    "kind": "steps",
    "initial_angle_deg": 10.0,
    "steps": [{"time_s": 0.2, "angle_deg": 10.0}],
    "duration_s": 1.0,
    "ramp_s": 0.5,
}


def _state(client: httpx.Client, want: str, timeout_s: float = 60.0) -> dict:
    give_up = time.monotonic() + timeout_s
    status: dict = {}
    while time.monotonic() < give_up:
        status = client.get("/api/status").json()
        if status["state"] == want:
            return status
        time.sleep(0.1)
    raise AssertionError(f"not {want} within {timeout_s} s: {status}")


def test_a_move_is_admitted_audited_and_refused_with_its_reason(server: Server):
    admin = server.client(server.token())
    operator = server.client(server.add_user(admin, "mover", "operator"))
    viewer = server.client(server.add_user(admin, "watcher", "viewer"))
    assert viewer.post("/api/move", json={"angle_deg": 30.0}).status_code == 403
    for body, field in (
        ({"angle_deg": 130.0}, "angle_deg"),  # beyond the joint's range
        ({"angle_deg": 30.0, "rate_deg_s": 50.0}, "rate_deg_s"),  # faster than a lowering may go
        ({"angle_deg": "NaN"}, "angle_deg"),
        ({}, "angle_deg"),
    ):
        refused = operator.post("/api/move", json=body)
        assert refused.status_code == 422, (body, refused.text)
        assert field in refused.text
    moved = operator.post("/api/move", json={"angle_deg": 30.0, "rate_deg_s": 10.0})
    assert moved.status_code == 200, moved.text
    assert moved.json()["applied"]["target_deg"] == pytest.approx(30.0)
    assert operator.post("/api/move", json={"angle_deg": 20.0}).status_code == 409  # moving already
    status = _state(operator, "IDLE")
    assert status["angle_deg"] == pytest.approx(30.0, abs=2.5)
    rows = admin.get("/api/audit", params={"limit": 50}).json()
    rows = rows["items"] if isinstance(rows, dict) else rows
    moves = [r for r in rows if r["action"] == "move"]
    assert {r["outcome"] for r in moves} >= {"applied", "refused"}

    # the next run's trajectory starts at 10 deg: refused as it was, or positioned there first
    run = {"payload_kg": 0.0, "controller": "ff+pid", "trajectory": STEPS}
    assert operator.post("/api/runs", json=run).status_code == 409
    started = operator.post("/api/runs", json={**run, "position_rate_deg_s": 10.0})
    assert started.status_code == 201, started.text
    run_id = started.json()["id"]
    _state(operator, "POSITIONING", 5.0)
    record = run_ended(operator, run_id, 60.0)
    assert record["status"] == "completed", record
    assert record["sample_count"] == pytest.approx(1001, abs=2)  # the trajectory's second, not the ramp
