"""The twin's routes on a real `pamlab serve` (no tuning cluster: the fit runs in a process of its own):
stored models from the service's own recorded runs, a counterfactual replay, the twin of a run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.app.conftest import start_server, stop_server
from tests.support.wait import wait_for

TRAJECTORY = {
    "kind": "lift-hold-return",
    "rest_angle_deg": 10.0,
    "hold_angle_deg": 30.0,
    "rest_s": 0.3,
    "lift_s": 3.0,
    "hold_s": 0.5,
    "return_s": 3.0,
    "final_rest_s": 0.3,
}


def _ended(client, run_id: int) -> dict:
    def done() -> dict | None:
        run = client.get(f"/api/runs/{run_id}").json()
        return run if run["status"] not in ("pending", "running") else None

    return wait_for(done, 120.0, 0.2)


def _field(response) -> tuple[list, str]:
    assert response.status_code == 422, response.text
    error = response.json()["detail"][0]
    return error["loc"], error["msg"]


@pytest.mark.server
def test_models_replay_and_twin_through_the_api(tmp_path: Path):
    server = start_server(f"sqlite:///{tmp_path / 'pamlab.db'}", tmp_path / "serve.log")
    try:
        admin = server.client(server.token())
        operator = server.client(server.add_user(admin, "olga", "operator"))
        viewer = server.client(server.add_user(admin, "vic", "viewer"))
        ids = []
        for payload_kg in (0.0, 30.0):
            body = {"payload_kg": payload_kg, "controller": "ff+fuzzy", "trajectory": TRAJECTORY}
            created = operator.post("/api/runs", json={**body, "position_rate_deg_s": 10.0})
            assert created.status_code == 201, created.text
            run = _ended(operator, created.json()["id"])
            assert run["status"] == "completed", run
            ids.append(run["id"])

        good = {"name": "arm", "runs": ids[:1], "holdout_runs": ids[1:], "parameters": ["viscous_damping_nms"]}
        assert viewer.post("/api/models", json=good).status_code == 403
        bad = [
            ({**good, "runs": [999]}, ["body", "runs", "0"], "no run 999"),
            ({**good, "parameters": ["warp_factor"]}, ["body", "parameters", "0"], "not a parameter"),
            (
                {**good, "bounds": {"viscous_damping_nms": [40.0, 10.0]}},
                ["body", "bounds", "viscous_damping_nms"],
                "below",
            ),
            ({**good, "runs": [ids[0], ids[0]]}, ["body", "runs", "1"], "named twice"),
            ({**good, "base": "moon-sim"}, ["body", "base"], "not a plant preset"),
        ]
        for body, loc, reason in bad:
            got_loc, msg = _field(operator.post("/api/models", json=body))
            assert [str(p) for p in got_loc] == loc and reason in msg, (body, got_loc, msg)
        nan = operator.post(
            "/api/models",
            content=json.dumps(good)[:-1] + ', "bounds": {"viscous_damping_nms": [NaN, 30]}}',
            headers={"Content-Type": "application/json"},
        )
        assert nan.status_code == 422, nan.text
        assert viewer.get("/api/models").json() == {"total": 0, "models": []}

        queued = operator.post("/api/models", json={**good, "starts": 1})
        assert queued.status_code == 202, queued.text
        assert (queued.json()["status"], queued.json()["version"]) == ("queued", 1)
        model = wait_for(
            lambda: (r := viewer.get("/api/models/arm").json())["status"] in ("done", "failed") and r, 180.0, 0.2
        )
        assert model["status"] == "done", model
        assert set(model["fit"]) >= {
            "train_angle_rms_deg",
            "holdout_angle_rms_deg",
            "holdout_pressure_rms_kpa",
            "base_holdout_angle_rms_deg",
        }
        assert model["identifiable"] == {"viscous_damping_nms": True}, model
        assert viewer.get("/api/models", params={"bad": 1}).status_code == 422
        assert viewer.get("/api/models/arm", params={"version": 1}).json()["version"] == 1
        assert viewer.get("/api/models/arm", params={"version": 2}).status_code == 404

        replay = {"controller": "ff+pid", "gains": {"k_p": 0.05}, "model": {"name": "arm", "version": 1}}
        assert viewer.post(f"/api/runs/{ids[0]}/replay", json=replay).status_code == 403
        loc, msg = _field(operator.post(f"/api/runs/{ids[0]}/replay", json={**replay, "model": {"name": "nope"}}))
        assert loc == ["body", "model", "name"], (loc, msg)
        made = operator.post(f"/api/runs/{ids[0]}/replay", json=replay)
        assert made.status_code == 201, made.text
        out = made.json()
        assert (out["status"], out["source_run_id"]) == ("completed", ids[0])
        assert out["metrics"]["nu"] is not None and out["sample_count"] > 3000
        assert viewer.get(f"/api/runs/{out['id']}/telemetry", params={"format": "csv"}).status_code == 200

        # the open-loop twin fits the run's initial state first (some 120 replays): seconds, more when loaded
        twin = viewer.get(f"/api/runs/{ids[1]}/twin", timeout=60.0).json()
        assert twin["model"] == {"name": "arm", "version": 1, "base": "paper-sim"}
        assert [p["name"] for p in twin["phases"]] == ["rest", "lift", "hold", "return", "final_rest"]
        assert all(p["angle_rms_deg"] is not None for p in twin["phases"])
        assert viewer.get(f"/api/runs/{ids[1]}/twin", params={"model": "nope"}).status_code == 422

        actions = {(a["action"], a["outcome"]) for a in admin.get("/api/audit", params={"limit": 200}).json()}
        assert {("model_create", "applied"), ("model_create", "invalid"), ("run_replay", "applied")} <= actions
        assert ("create_model", "denied") in actions  # the viewer's 403, recorded by the guard
    finally:
        stop_server(server)
