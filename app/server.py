"""`pamlab serve`: the web process (uvicorn + FastAPI), which starts the control process and the database."""

from __future__ import annotations

import uvicorn

from app.main import create_app
from app.settings import Settings


def serve(settings: Settings) -> None:
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="warning",
        ws_ping_interval=10.0,
        ws_ping_timeout=10.0,
    )
