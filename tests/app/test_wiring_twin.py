"""The twin's services are built with every other service in app/wiring.py (build), not on a route's
first use: the routes of app/api/models.py only reach them."""

from __future__ import annotations

import asyncio
from datetime import UTC, datetime
from pathlib import Path

from app.db.engine import make_engine, migrate, session_factory
from app.db.plant_models import PlantModel
from app.settings import Settings
from app.wiring import build


def test_the_twins_services_are_built_in_one_place_with_the_others(tmp_path: Path):
    url = f"sqlite:///{tmp_path / 'wiring.db'}"
    migrate(url)
    engine = make_engine(url)
    with session_factory(engine).begin() as session:  # a fit the previous start left running
        common = {"base": "paper-sim", "requested": {}, "runs": {}, "created_by": "test"}
        session.add(PlantModel(name="arm", version=1, status="running", started_at=datetime.now(UTC), **common))
    engine.dispose()
    settings = Settings(database_url=url, viser_port=0, sim_rig="wiring-twin-test")
    loop = asyncio.new_event_loop()
    w = build(settings, loop)
    try:
        assert w.models.cluster == w.tuning.cluster_client and w.models.audit is w.audit_log
        assert w.replays.audit is w.audit_log and w.residuals.replays is w.replays
        assert not w.residuals.started  # built, not started
        assert w.models.interrupted == ["arm v1"]  # marked failed at the build, before any request
        assert w.models.get("arm")["status"] == "failed"
        services = w.services()
        assert (services.models, services.replays) == (w.models, w.replays)
    finally:
        w.client.ring.close(unlink=True)
        w.client.heartbeat.close(unlink=True)
        w.engine.dispose()
        loop.close()
