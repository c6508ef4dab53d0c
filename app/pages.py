"""What create_app (app/main.py) adds to the app besides the API's routers: the check that a GET names only
its route's query parameters, Swagger UI at /docs from this service's own copy, and the panel's mount."""

from __future__ import annotations

import base64
import hashlib
import re
from collections.abc import MutableMapping
from typing import Any

from fastapi import FastAPI, Request
from fastapi.dependencies.models import Dependant
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse
from fastapi.routing import APIRoute
from starlette.routing import Match, Mount

from app.middleware import PAGE_CSP

_DECLARED_QUERY: dict[int, frozenset[str]] = {}


def _declared_query(dependant: Dependant) -> frozenset[str]:
    names = {param.alias for param in dependant.query_params}
    for sub in dependant.dependencies:
        names |= _declared_query(sub)
    return frozenset(names)


async def known_query_only(request: Request) -> None:
    """A GET with a query parameter its route does not take is refused (422, naming it): a misspelt filter
    (`stauts=failed`, `from=` for `since=`) would otherwise answer everything, as if it had been applied.
    Async: a sync dependency would queue in the threadpool."""
    if request.method != "GET" or not request.query_params:
        return
    route = request.scope.get("route")
    if not isinstance(route, APIRoute):
        return
    declared = _DECLARED_QUERY.get(id(route))
    if declared is None:
        declared = _DECLARED_QUERY[id(route)] = _declared_query(route.dependant)
    unknown = sorted(set(request.query_params) - declared)
    if unknown:
        known = ", ".join(sorted(declared)) or "none"
        raise RequestValidationError(
            [
                {
                    "loc": ("query", name),
                    "msg": f"not a parameter of this route (it takes: {known})",
                    "type": "extra_forbidden",
                    "input": request.query_params[name],
                }
                for name in unknown
            ]
        )


SWAGGER_UI = "/node_modules/swagger-ui-dist"  # npm's swagger-ui-dist (static/package.json), served as the panel is
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)


def csp_with_inline_scripts(html: str) -> str:
    """PAGE_CSP, letting the inline scripts of `html` run, and no other: each by its hash."""
    hashes = " ".join(
        f"'sha256-{base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()}'"
        for script in _INLINE_SCRIPT.findall(html)
    )
    return PAGE_CSP.replace("script-src 'self'", f"script-src 'self' {hashes}")


def serve_docs(app: FastAPI) -> None:
    """Swagger UI at /docs, its assets from this service: a rig PC off the internet gets the page too."""
    page = get_swagger_ui_html(
        openapi_url=app.openapi_url or "/openapi.json",
        title=f"{app.title} API",
        swagger_js_url=f"{SWAGGER_UI}/swagger-ui-bundle.js",
        swagger_css_url=f"{SWAGGER_UI}/swagger-ui.css",
        swagger_favicon_url="/favicon.svg",
        oauth2_redirect_url="/docs/oauth2-redirect",
        swagger_ui_parameters={"validatorUrl": None},  # else it sends the OpenAPI to swagger.io for a badge
    )
    redirect = get_swagger_ui_oauth2_redirect_html()
    page_csp = csp_with_inline_scripts(bytes(page.body).decode())
    redirect_csp = csp_with_inline_scripts(bytes(redirect.body).decode())

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        return HTMLResponse(page.body, headers={"Content-Security-Policy": page_csp})

    @app.get("/docs/oauth2-redirect", include_in_schema=False)
    async def docs_oauth2_redirect() -> HTMLResponse:
        return HTMLResponse(redirect.body, headers={"Content-Security-Policy": redirect_csp})


class PanelMount(Mount):
    """The panel's static files at /, but never for an API path: there a wrong method stays a 405 naming
    the allowed ones, and an unknown path a 404."""

    def matches(self, scope: MutableMapping[str, Any]) -> tuple[Match, MutableMapping[str, Any]]:
        if scope.get("path", "").startswith(("/api/", "/ws/", "/view3d")):
            return Match.NONE, {}
        return super().matches(scope)
