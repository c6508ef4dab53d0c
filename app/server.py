"""`pamlab serve`: the web process (uvicorn + FastAPI), which starts the control process and the database."""

from __future__ import annotations

import logging

import uvicorn

from app.main import create_app
from app.settings import Settings

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"  # as the control process writes its log


def serve(settings: Settings) -> None:
    # the web process's own log: state changes, faults, command outcomes and runs (INFO and up); only
    # pamlab's loggers, so the libraries' chatter stays at their own defaults
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    ours = logging.getLogger("pamlab")
    ours.setLevel(logging.INFO)
    ours.addHandler(handler)
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="warning",
        ws_ping_interval=10.0,
        ws_ping_timeout=10.0,
    )
