"""Tuning through a real `pamlab serve`: 422 and nothing queued for a bad spec, a grid job on the service's
Dask cluster equal to the report's grid, progress on the WebSocket, cancel, and a stop mid-job leaving the
job interrupted with its points for the next start."""

from __future__ import annotations

import asyncio
import json
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
import websockets

from app.report.study import fuzzy_grid
from tests.app.conftest import start_server, stop_server
from tests.app.tuning.conftest import SHORT
from tests.support.wait import job_ended, wait_for

GRID = {
    "controller": "fuzzy",
    "gains": [
        {"name": "g1", "low": 0.3, "high": 0.75, "points": 4},
        {"name": "h", "low": 0.5, "high": 1.4, "points": 4},
    ],
    "fixed_gains": {"g2": 0.6},
    "payloads_kg": [23.0],
}
BIG = {
    **GRID,
    "gains": [
        {"name": "g1", "low": 0.2, "high": 1.0, "points": 30},
        {"name": "h", "low": 0.3, "high": 1.5, "points": 30},
    ],
}


def _utc(text: str) -> datetime:
    value = datetime.fromisoformat(text.replace("Z", "+00:00"))
    return value if value.tzinfo is not None else value.replace(tzinfo=UTC)


async def _tuning_messages(url: str, token: str, stop: asyncio.Event) -> list[dict]:
    out = []
    async with websockets.connect(f"{url}/ws/telemetry?rate_hz=1") as ws:
        await ws.send(json.dumps({"token": token}))  # signed in by the first message
        while not stop.is_set():
            try:
                message = json.loads(await asyncio.wait_for(ws.recv(), timeout=0.5))
            except TimeoutError:
                continue
            if message["type"] == "tuning":
                out.append(message)
                if message["status"] in ("completed", "failed", "cancelled"):
                    return out
    return out


def test_tuning_jobs_through_the_service(database_url, tmp_path, monkeypatch):
    monkeypatch.setenv("PAMLAB_DASK_WORKERS", "2")
    server = start_server(database_url, tmp_path / "serve.log", tuning_cluster=True)
    try:
        admin = server.client(server.token())
        operator = server.client(server.add_user(admin, "tina", "operator"))
        viewer = server.client(server.add_user(admin, "vic", "viewer"))
        assert viewer.post("/api/tuning", json=GRID).status_code == 403

        bad = operator.post("/api/tuning", json={**GRID, "gains": [{"name": "k_p", "low": 1, "high": 2}]})
        assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "gains", "0", "name"]
        out_of_bounds = operator.post("/api/tuning", json={**GRID, "gains": [{"name": "h", "low": 0.5, "high": 9}]})
        assert out_of_bounds.status_code == 422 and "own bounds" in out_of_bounds.json()["detail"][0]["msg"]
        nan = operator.post(
            "/api/tuning",
            content=json.dumps({**GRID, "gains": [{"name": "h", "low": float("nan"), "high": 1.0}]}),
            headers={"Content-Type": "application/json"},
        )
        assert nan.status_code == 422
        huge = {
            **GRID,
            "gains": [
                {"name": "g1", "low": 0.1, "high": 1, "points": 201},
                {"name": "h", "low": 0.1, "high": 1, "points": 201},
            ],
        }
        assert operator.post("/api/tuning", json=huge).status_code == 422
        assert operator.get("/api/tuning").json()["total"] == 0

        token = operator.headers["Authorization"].split()[1]

        async def submit_and_watch() -> tuple[dict, list[dict]]:
            stop = asyncio.Event()
            watcher = asyncio.create_task(_tuning_messages(server.url.replace("http", "ws"), token, stop))
            await asyncio.sleep(0.5)
            created = await asyncio.to_thread(operator.post, "/api/tuning", json=GRID)
            assert created.status_code == 201, created.text
            job = await asyncio.to_thread(job_ended, operator, created.json()["id"])
            await asyncio.sleep(0.5)
            stop.set()
            return job, await watcher

        job, pushed = asyncio.run(submit_and_watch())
        assert job["status"] == "completed", job
        assert job["progress"]["points_done"] == job["progress"]["points_total"] == 16
        assert pushed and pushed[-1]["status"] == "completed" and pushed[-1]["progress"]["points_done"] == 16
        g1, h = np.round(np.linspace(0.3, 0.75, 4), 10), np.round(np.linspace(0.5, 1.4, 4), 10)
        grid = fuzzy_grid("paper-sim", g1, h)
        best = job["result"]["per_payload"][0]["best"]["j"]["gains"]
        assert (best["g1"], best["h"]) == grid.best("j")
        np.testing.assert_allclose(job["result"]["per_payload"][0]["maps"]["j"], grid.j, rtol=1e-9)
        with_points = operator.get(f"/api/tuning/{job['id']}", params={"points": True}).json()
        assert len(with_points["points"]) == 16 and all(p["j"] is not None for p in with_points["points"])

        responses = operator.get(f"/api/tuning/{job['id']}/responses").json()
        assert sorted(responses["series"]) == ["best j", "best nu", "best omega"]
        assert len(responses["t"]) == len(responses["series"]["best j"]) == 25_000 // 20
        assert max(responses["theta_desired_deg"]) == pytest.approx(80.0, abs=0.1)

        big = operator.post("/api/tuning", json=BIG).json()
        cancelled = operator.post(f"/api/tuning/{big['id']}/cancel")
        assert cancelled.status_code == 200
        done = job_ended(operator, big["id"])
        assert done["status"] == "cancelled" and done["progress"]["points_done"] < 900
        assert operator.post(f"/api/tuning/{big['id']}/cancel").status_code == 409
        assert operator.post("/api/tuning/999/cancel").status_code == 404

        running = operator.post("/api/tuning", json={**BIG, "trajectory": SHORT | {"hold_s": 20.0}}).json()
        wait_for(lambda: operator.get(f"/api/tuning/{running['id']}").json()["progress"]["points_done"] > 0, 60.0, 0.1)
    finally:
        stop_server(server)
    # no cluster: what is left to see (the interrupted job, the refused resumes) is the database's
    again = start_server(database_url, tmp_path / "serve2.log")
    try:
        client = again.client(again.token())
        after = client.get(f"/api/tuning/{running['id']}", params={"points": True}).json()
        assert after["status"] == "interrupted"
        assert 0 < len(after["points"]) == after["progress"]["points_done"] < 900
        listed = client.get("/api/tuning").json()
        assert [j["status"] for j in listed["jobs"]] == ["interrupted", "cancelled", "completed"]
        ran_s = after["progress"]["elapsed_s"]
        assert _utc(after["ended_at"]) <= _utc(after["started_at"]) + timedelta(seconds=ran_s + 5)
        viewer = again.client(again.add_user(client, "val", "viewer"))
        assert viewer.post(f"/api/tuning/{running['id']}/resume").status_code == 403
        refused = client.post(f"/api/tuning/{running['id']}/resume")  # a grid job: nothing to go on with
        assert refused.status_code == 409 and "only an Optuna job resumes" in refused.text
        assert client.post("/api/tuning/999/resume").status_code == 404
    finally:
        stop_server(again)
