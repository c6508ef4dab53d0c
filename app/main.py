"""The web process's FastAPI app: its routers, error answers (app/error_handlers.py) and layers
(app/middleware.py, app/pages.py).
Its services are built, started and stopped by app/wiring.py, the app's lifespan."""

from __future__ import annotations

import logging
from pathlib import Path

from fastapi import Depends, FastAPI
from fastapi.staticfiles import StaticFiles
from sqlalchemy.orm import Session, sessionmaker

from app.api import foxglove as foxglove_routes
from app.api import metrics as metrics_routes
from app.api import models as models_routes
from app.api import routes, view3d, ws
from app.api import tuning as tuning_routes
from app.api.deps import Services
from app.error_handlers import install_error_handlers
from app.middleware import AuditGuard, BodyLimit, LastResort, SecurityHeaders
from app.pages import PanelMount, known_query_only, serve_docs
from app.schemas.common import errors
from app.services.audit import AuditLog
from app.settings import Settings
from app.wiring import serving

log = logging.getLogger("pamlab")
STATIC = Path(__file__).resolve().parents[1] / "static"


def create_app(settings: Settings) -> FastAPI:
    app = FastAPI(
        title="pamlab",
        version="0.1.0",
        lifespan=lambda app: serving(app, settings),  # the services: built, served and stopped (app/wiring.py)
        description="Operator control and tuning of a PAM heavy-lift arm.",
        docs_url=None,  # served below, from this service's own copy of Swagger UI
        redoc_url=None,  # ReDoc would come from a CDN, and /docs says the same
    )
    serve_docs(app)
    app.include_router(routes.router, dependencies=[Depends(known_query_only)])
    app.include_router(ws.router)
    app.include_router(view3d.router)
    app.include_router(foxglove_routes.router)
    app.include_router(metrics_routes.router)
    app.include_router(tuning_routes.router, dependencies=[Depends(known_query_only)], responses=errors(422))
    app.include_router(models_routes.router, dependencies=[Depends(known_query_only)], responses=errors(422))

    install_error_handlers(app)

    if (STATIC / "index.html").exists():
        app.router.routes.append(PanelMount("/", app=StaticFiles(directory=STATIC, html=True), name="panel"))
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    app.add_middleware(LastResort)  # inside AuditGuard, which so sees (and records) its 500s

    def audit_sessions() -> sessionmaker[Session] | None:
        services: Services | None = getattr(app.state, "services", None)
        return services.users.sessions if services is not None else None

    def audit_writer() -> AuditLog | None:
        services: Services | None = getattr(app.state, "services", None)
        return services.control.audit if services is not None else None

    app.add_middleware(AuditGuard, sessions=audit_sessions, audit_log=audit_writer)  # it sees the 413s too
    app.add_middleware(LastResort)  # for an error in AuditGuard itself
    app.add_middleware(SecurityHeaders)
    return app
