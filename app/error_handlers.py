"""How the API answers errors: bad input as 422 with the field and the reason, the service's own errors
(404, 409, 422), a database or control process that is down as 503, and a 405 naming every method."""

from __future__ import annotations

import json
import logging
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from fastapi.routing import APIRoute, iter_route_contexts
from sqlalchemy.exc import DBAPIError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import compile_path

from app.control.web.client import ControlUnavailable
from app.json_safe import json_safe
from app.services.errors import Conflict, Invalid, NotFound

log = logging.getLogger("pamlab")


def _echo(value: Any) -> Any:
    cleaned = json_safe(value)
    try:
        json.dumps(cleaned, allow_nan=False)
    except (TypeError, ValueError):
        return repr(value)[:200]
    return cleaned


def install_error_handlers(app: FastAPI) -> None:
    """Installs the handlers; call it after every router is included (a 405 names the methods of the
    routes there are then)."""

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
