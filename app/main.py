"""The web process's FastAPI app: its routers, error mapping and layers (app/middleware.py, app/pages.py).
Its services are built, started and stopped by app/wiring.py, the app's lifespan."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path

from app.api import foxglove as foxglove_routes
from app.api import metrics as metrics_routes
from app.api import models as models_routes
from app.api import routes, view3d, ws
from app.api import tuning as tuning_routes
from app.api.deps import Services
from app.control.web.client import ControlUnavailable
from app.json_safe import json_safe
from app.middleware import AuditGuard, BodyLimit, LastResort, SecurityHeaders
from app.pages import PanelMount, known_query_only, serve_docs
from app.schemas.api import errors
from app.services.audit import AuditLog
from app.services.errors import Conflict, Invalid, NotFound
from app.settings import Settings
from app.wiring import serving

log = logging.getLogger("pamlab")
STATIC = Path(__file__).resolve().parents[1] / "static"


def _echo(value: Any) -> Any:
    cleaned = json_safe(value)
    try:
        json.dumps(cleaned, allow_nan=False)
    except (TypeError, ValueError):
        return repr(value)[:200]
    return cleaned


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

    @app.exception_handler(RequestValidationError)
    async def _unprocessable(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # the offending input may itself be NaN or infinity, which strict JSON cannot carry back
        errors = [
            {"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"], "input": _echo(e.get("input"))}
            for e in exc.errors()
        ]
        return JSONResponse({"detail": errors}, status_code=422)

    # every path and its methods, to name them all in a 405 (Starlette names those of one route only)
    http_routes = [
        (compile_path(c.path)[0], c.original_route.methods or set())
        for c in iter_route_contexts(app.routes)
        if isinstance(c.original_route, APIRoute) and c.path
    ]

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, exc: StarletteHTTPException) -> Response:
        if exc.status_code == 400:  # FastAPI's "error parsing the body": bad input like any other
            detail = [{"loc": ["body"], "msg": str(exc.detail), "type": "body_unreadable"}]
            return JSONResponse({"detail": detail}, status_code=422)
        if exc.status_code == 405:
            # Starlette names the methods of the first route of this path only; a client needs all of them
            allowed = sorted(
                {method for path, methods in http_routes if path.match(request.url.path) for method in methods}
            )
            headers = {"Allow": ", ".join(allowed)}
            return JSONResponse({"detail": "Method Not Allowed"}, status_code=405, headers=headers)
        return await http_exception_handler(request, exc)

    @app.exception_handler(NotFound)
    async def _not_found(_request: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse({"detail": f"{exc} not found"}, status_code=404)

    @app.exception_handler(Conflict)
    async def _conflict(_request: Request, exc: Conflict) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=409)

    @app.exception_handler(Invalid)
    async def _invalid(_request: Request, exc: Invalid) -> JSONResponse:
        loc = ["body", *exc.field.split(".")]
        error: dict[str, Any] = {"loc": loc, "msg": exc.reason, "type": "value_error"}
        if exc.ctx is not None:
            error["ctx"] = exc.ctx
        return JSONResponse({"detail": [error]}, status_code=422)

    @app.exception_handler(DBAPIError)
    async def _database_unavailable(_request: Request, exc: DBAPIError) -> JSONResponse:
        # a database that is down or full: the answer says so, and the connection stays usable
        log.error("database error: %s", exc.orig if exc.orig is not None else exc)
        reason = f"the database is unavailable: {type(exc.orig).__name__}: {exc.orig}"[:300]
        return JSONResponse({"detail": reason}, status_code=503, headers={"Retry-After": "5"})

    @app.exception_handler(ControlUnavailable)
    async def _unavailable(_request: Request, exc: ControlUnavailable) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=503)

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
