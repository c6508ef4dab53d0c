"""`GET /api/runs` shows each completed run's twin residual on a real `pamlab serve`: computed by the web
process's thread after the run ends (app/services/twin_residuals.py), not by the route."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.app.api.test_models import TRAJECTORY, _ended
from tests.app.conftest import start_server, stop_server
from tests.support.wait import wait_for


@pytest.mark.server
def test_a_completed_run_gets_its_twin_residual_in_the_run_list(tmp_path: Path):
    server = start_server(f"sqlite:///{tmp_path / 'pamlab.db'}", tmp_path / "serve.log")
    try:
        operator = server.client(server.token())
        body = {"payload_kg": 11.0, "controller": "ff+pid", "trajectory": TRAJECTORY, "position_rate_deg_s": 10.0}
        created = operator.post("/api/runs", json=body)
        assert created.status_code == 201, created.text
        run_id = created.json()["id"]
        assert _ended(operator, run_id)["status"] == "completed"

        def listed() -> dict | None:
            item = next(i for i in operator.get("/api/runs").json()["items"] if i["id"] == run_id)
            return item if item["twin_residual_deg"] is not None else None

        item = wait_for(listed, 120.0, 0.2)
        # the simulated rig is paper-sim, the chosen model while none is stored: the residual is the sensors'
        # noise and the loop's own positioning, well under a degree; the same figure as the run's twin
        assert item["twin_model"] == {"name": "paper-sim", "version": None}
        assert 0.0 < item["twin_residual_deg"] < 1.0, item
        twin = operator.get(f"/api/runs/{run_id}/twin").json()
        assert item["twin_residual_deg"] == pytest.approx(twin["angle_rms_deg"], rel=1e-9)
    finally:
        stop_server(server)
