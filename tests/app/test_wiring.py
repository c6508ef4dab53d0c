"""The web process's services are built in one place (app/wiring.py), each given what it needs when it is
made: no service is completed by a setter after construction."""

from __future__ import annotations

import asyncio
from pathlib import Path

from app.settings import Settings
from app.wiring import build, connect


def test_the_services_are_built_in_one_place_each_with_what_it_needs(tmp_path: Path):
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'wiring.db'}", viser_port=0, sim_rig="wiring-test")
    loop = asyncio.new_event_loop()
    w = build(settings, loop)
    try:
        assert w.runs.presence is w.presence and w.runs.schedules is w.tuning.schedules
        assert w.runs.control is w.control and w.control.client is w.client
        assert w.client.config.rate_hz == 1000.0  # the simulator's own default (its capabilities)
        assert not w.client.process.is_alive()  # built, not started
        connect(w)
        services = w.services()
        assert (services.runs, services.control, services.hub, services.users) == (w.runs, w.control, w.hub, w.users)
    finally:
        w.client.ring.close(unlink=True)
        w.client.heartbeat.close(unlink=True)
        w.engine.dispose()
        loop.close()
