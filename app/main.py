"""The web process: FastAPI app, its start-up (database, admin, control process, pump, recorder) and
shutdown, error mapping and the request-size limit."""

from __future__ import annotations

import asyncio
import base64
import gc
import hashlib
import json
import logging
import re
import sys
from collections.abc import AsyncIterator, Awaitable, Callable, Iterable, MutableMapping
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, Request
from fastapi.dependencies.models import Dependant
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html, get_swagger_ui_oauth2_redirect_html
from fastapi.responses import HTMLResponse, JSONResponse, Response
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Mount, compile_path

from app.api import routes, view3d, ws
from app.api import tuning as tuning_routes
from app.api.deps import Services
from app.auth import Tickets, Tokens
from app.children import end_process
from app.control.drivers.sim_memory import forget_arm, rig_for_database
from app.control.proc.process import LoopConfig
from app.control.shared.commands import Ack, Event
from app.control.shared.ring import TelemetryRing
from app.control.shared.safety import Limits, State, Trip
from app.control.web.client import ControlClient, ControlUnavailable
from app.db.engine import make_engine, migrate, session_factory
from app.json_safe import json_safe
from app.schemas.api import errors
from app.services import audit, takeover
from app.services.audit import AuditLog
from app.services.control import ControlService
from app.services.errors import Conflict, Invalid, NotFound
from app.services.health import DatabaseProbe, Health
from app.services.hub import TelemetryHub
from app.services.presence import PresenceWatch
from app.services.recorder import Recorder
from app.services.runs import RunService, discard_ring, note_ring, previous_ring
from app.services.telemetry import TelemetryPump
from app.services.tuning import TuningService
from app.services.users import PresetService, UserService
from app.settings import Settings
from app.view3d import ArmView

log = logging.getLogger("pamlab")
STATIC = Path(__file__).resolve().parents[1] / "static"
HEARTBEAT_PERIOD_S = 0.02


async def _beat(client: ControlClient) -> None:
    """The heartbeat comes from the event loop that serves the API: when the API is wedged, it stops."""
    while True:
        client.beat()
        await asyncio.sleep(HEARTBEAT_PERIOD_S)


def simulated_rig(settings: Settings) -> str:
    return settings.sim_rig or rig_for_database(settings.database_url)


def loop_config(settings: Settings) -> LoopConfig:
    rate_hz = settings.rate_hz()
    dt = 1.0 / rate_hz
    return LoopConfig(
        rate_hz=rate_hz,
        driver=settings.driver,
        seed=settings.sim_seed,
        rest_angle_deg=settings.rest_angle_deg,
        plant=settings.sim_plant,
        realtime=settings.realtime,
        driver_modules=tuple(settings.driver_modules),
        driver_options=(
            {"sim_rig": simulated_rig(settings), "sim_plant_overrides": settings.sim_plant_overrides}
            if settings.driver == "sim"
            else {}
        ),
        limits=Limits(
            tick_s=dt,
            heartbeat_timeout_s=settings.heartbeat_timeout_s,
            following_error_deg=settings.following_error_deg,
            following_error_s=settings.following_error_s,
            max_speed_deg_s=settings.max_speed_deg_s,
            stale_reads=settings.stale_reads,
        ),
    )


class BodyLimit:
    """413 for a request body over the limit, declared or streamed (chunked): the body is read here, up to
    the limit, before the app sees any of it, so no parser in the app can turn the overflow into a 400."""

    def __init__(self, app: Any, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", [])).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await _too_large(send, self.limit)
            return
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break  # the client went away: the app will see the disconnect
            body += message.get("body", b"")
            if len(body) > self.limit:
                await _too_large(send, self.limit)
                return
            if not message.get("more_body", False):
                break
        where = _lone_surrogate(bytes(body))
        if where is not None:
            await _unprocessable_text(send, where)
            return
        first: dict[str, Any] | None = (
            {"type": "http.request", "body": bytes(body), "more_body": False}
            if message["type"] == "http.request"
            else message
        )

        async def replay() -> dict[str, Any]:
            nonlocal first
            if first is not None:
                message, first = first, None
                return message
            return await receive()

        await self.app(scope, replay, send)


async def _too_large(send: Callable[[dict[str, Any]], Awaitable[None]], limit: int) -> None:
    body = f'{{"detail":"request body over {limit} bytes"}}'.encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


# a UTF-16 surrogate as a JSON escape, or as the bytes Python's JSON decoder lets through ("surrogatepass")
_SURROGATE = re.compile(rb"\\u[dD][89a-fA-F][0-9a-fA-F]{2}|\xed[\xa0-\xbf]")


def _lone_surrogate(body: bytes) -> list[str | int] | None:
    """Where a JSON body holds a lone surrogate (half of a UTF-16 pair, no character): no part of the app can
    encode it back, into an answer, a log line or the database. The location, or None."""
    if _SURROGATE.search(body) is None:
        return None
    try:
        document = json.loads(body)
    except ValueError:
        return None  # not JSON: the route's own parser refuses it
    return _surrogate_in(document, ["body"])


def _surrogate_in(value: Any, loc: list[str | int]) -> list[str | int] | None:
    if isinstance(value, str):
        return loc if _has_surrogate(value) else None
    items: Iterable[tuple[str | int, Any]]
    if isinstance(value, dict):
        for key in value:
            if _has_surrogate(key):
                return [*loc, _escaped(key)]
        items = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = _surrogate_in(item, [*loc, key])
        if found is not None:
            return found
    return None


def _has_surrogate(text: str) -> bool:
    # paired escapes were joined into one character by the decoder: what is left in this range is alone
    return any("\ud800" <= ch <= "\udfff" for ch in text)


def _escaped(text: str) -> str:
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


async def _unprocessable_text(send: Callable[[dict[str, Any]], Awaitable[None]], loc: list[str | int]) -> None:
    error = {"loc": loc, "msg": "a lone UTF-16 surrogate is not a character", "type": "string_unicode"}
    body = json.dumps({"detail": [error]}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 422,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


def _echo(value: Any) -> Any:
    cleaned = json_safe(value)
    try:
        json.dumps(cleaned, allow_nan=False)
    except (TypeError, ValueError):
        return repr(value)[:200]
    return cleaned


def _say(doing: str) -> None:
    """What the start-up is waiting for, as it begins to."""
    print(f"pamlab: {doing} ...", file=sys.stderr, flush=True)


def _announce_admin_password(password: str) -> None:
    """The generated admin password, last of the start-up lines and framed, so it is not lost among them."""
    lines = [
        "pamlab: created the user 'admin' with this password (shown only now):",
        f"    {password}",
        "Lost it? Set a new one with: pamlab user set-password admin",
    ]
    rule = "=" * max(len(line) for line in lines)
    print("\n".join(["", rule, *lines, rule, ""]), file=sys.stderr, flush=True)


MUTATING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
# requests that change nothing, though sent as POST: not audited
UNAUDITED = frozenset({"/api/trajectory/preview", "/api/auth/token", "/api/ws-ticket", "/api/view3d/session"})
OUTCOMES = {401: "denied", 403: "denied", 413: "invalid", 422: "invalid"}
ESTOP = "/api/estop"  # audited off the request path (it waits on nothing), except when refused at the door


class AuditGuard:
    """Every request that changes something or tries to has an audit row, committed before its answer is
    sent: the services write the rows that carry detail; a request that ended before reaching one (no token,
    wrong role, invalid input, unknown id, body too large) gets its row here."""

    def __init__(
        self,
        app: Any,
        sessions: Callable[[], sessionmaker[Session] | None],
        audit_log: Callable[[], AuditLog | None] = lambda: None,
    ) -> None:
        self.app = app
        self.sessions = sessions
        self.audit_log = audit_log

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        path = scope.get("path", "")
        if (
            scope["type"] != "http"
            or scope.get("method") not in MUTATING
            or not path.startswith("/api/")
            or path in UNAUDITED
        ):
            await self.app(scope, receive, send)
            return
        rows = audit.rows_this_request()

        async def audited_send(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start" and not rows:
                code = int(message["status"])
                if path != ESTOP or code in (401, 403, 413, 422):
                    await asyncio.to_thread(self._record, scope, code)
            await send(message)

        await self.app(scope, receive, audited_send)

    def _record(self, scope: dict[str, Any], code: int) -> None:
        sessions = self.sessions()
        if sessions is None:
            return
        principal = scope.get("state", {}).get("principal")
        route = scope.get("route")
        action = getattr(route, "name", None) or f"{scope['method']} {scope['path'][:40]}"
        outcome = "applied" if code < 300 else OUTCOMES.get(code, "refused" if code < 500 else "error")
        actor = principal.username if principal is not None else audit.ANONYMOUS
        request = {"method": scope["method"], "path": scope["path"][:200]}
        log_ = self.audit_log()
        if log_ is not None:  # stored now, or queued while the database refuses it
            log_.now(actor, action, request, outcome, f"HTTP {code}")
        else:
            audit.record(sessions, actor, action, request, outcome, f"HTTP {code}")


class LastResort:
    """An exception no handler took is logged and answered with a plain 500, and goes no further: passed on,
    Starlette's outermost layer would answer it past the security headers, and uvicorn would then drop the
    connection, failing the client's next request on it too. Once a response has started there is no clean
    answer left to give, and the exception is passed on."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def noting_send(message: dict[str, Any]) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, noting_send)
        except Exception:
            if started:
                raise
            log.exception("unhandled error in %s %s", scope.get("method"), scope.get("path"))
            body = b'{"detail":"internal error; the service log has the cause"}'
            headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
            await send({"type": "http.response.start", "status": 500, "headers": headers})
            await send({"type": "http.response.body", "body": body})


SECURITY_HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"SAMEORIGIN"),  # the panel frames the 3D view; nothing else frames either
]
# RFC 6749 5.1 for the token, and every other API answer: none is for a shared cache or the disk
API_HEADERS = [(b"cache-control", b"no-store")]


class SecurityHeaders:
    """Headers a browser needs to keep a page of this service from being sniffed, framed, leaked or cached;
    on every answer, 500s included (the outermost of the app's layers, outside LastResort)."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        path = scope.get("path", "")
        if path.startswith("/api/"):
            wanted = [*SECURITY_HEADERS, *API_HEADERS, (b"content-security-policy", API_CSP.encode())]
        elif path.startswith("/view3d"):
            wanted = SECURITY_HEADERS
        else:  # the panel, /docs (which brings a CSP of its own), /openapi.json
            wanted = [*SECURITY_HEADERS, (b"content-security-policy", PAGE_CSP.encode())]

        async def with_headers(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                present = {name.lower() for name, _ in message.get("headers", [])}
                extra = [(name, value) for name, value in wanted if name not in present]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        await self.app(scope, receive, with_headers)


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
# What a page of the panel may load: its own scripts only (no inline script, no eval), styles inline too
# (Plotly sets style attributes), images from itself or drawn (data:, blob:), its API and WebSocket ('self'
# is ws: and wss: too), the 3D view in a frame. /view3d is viser's page, with its own needs: not covered.
PAGE_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "font-src 'self' data:; connect-src 'self'; frame-src 'self'; object-src 'none'; "
    "base-uri 'none'; form-action 'self'; frame-ancestors 'self'"
)
API_CSP = "default-src 'none'; frame-ancestors 'none'"  # an answer of the API opened as a page runs nothing
_INLINE_SCRIPT = re.compile(r"<script>(.*?)</script>", re.DOTALL)


def _csp_with_inline_scripts(html: str) -> str:
    """PAGE_CSP, letting the inline scripts of `html` run, and no other: each by its hash."""
    hashes = " ".join(
        f"'sha256-{base64.b64encode(hashlib.sha256(script.encode()).digest()).decode()}'"
        for script in _INLINE_SCRIPT.findall(html)
    )
    return PAGE_CSP.replace("script-src 'self'", f"script-src 'self' {hashes}")


def _serve_docs(app: FastAPI) -> None:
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
    page_csp = _csp_with_inline_scripts(bytes(page.body).decode())
    redirect_csp = _csp_with_inline_scripts(bytes(redirect.body).decode())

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


def create_app(settings: Settings) -> FastAPI:
    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        migrate(settings.database_url)
        engine = make_engine(settings.database_url)
        sessions = session_factory(engine)
        users = UserService(sessions)
        generated = users.ensure_admin(settings.admin_password)
        config = loop_config(settings)
        dt = 1.0 / config.rate_hz
        try:
            previous = takeover.begin(sessions)
        except takeover.ServiceBusy as exc:
            print(f"pamlab: {exc}", file=sys.stderr, flush=True)
            raise
        latched = Trip(State.HOLD, previous.latched_reason) if previous.latched_reason else None
        client = ControlClient(config, initial=latched)
        pump = TelemetryPump(client.reader(), config.rate_hz)
        audit_log = AuditLog(sessions)
        control = ControlService(client, pump, sessions, settings.rest_angle_deg, settings.viser_port, audit_log)
        runs = RunService(sessions, control, dt)
        runs.presence = PresenceWatch(settings.presence_timeout_s, control.current_run, control.hold)
        aborted = runs.mark_interrupted(previous_ring(sessions, client.ring.name))
        if aborted:
            log.warning("marked interrupted runs as aborted: %s", aborted)
        # its ring is read: now the previous control process leaves, before this start's opens the rig
        if previous.orphan_pid is not None and not takeover.stop_orphan(previous.orphan_pid):
            raise RuntimeError(f"the previous control process (pid {previous.orphan_pid}) does not exit")
        if previous.previous_ring is not None:
            discard_ring(previous.previous_ring)
        recorder = Recorder(sessions, dt, settings.telemetry_flush_s)
        hub = TelemetryHub(asyncio.get_running_loop(), pump.health)
        for listener in (control.on_message, recorder.on_message, hub.on_message, runs.on_message):
            client.add_listener(listener)

        def note_control(message: Event | Ack) -> None:
            if isinstance(message, Event) and message.kind == "ready":
                takeover.note_control(sessions, int(message.data["pid"]), client.ring.name)

        client.add_listener(note_control)

        def follow_ring(reader: TelemetryRing, _old: TelemetryRing | None) -> None:
            pump.switch_ring(reader)
            note_ring(sessions, reader.name)

        client.on_new_ring(follow_ring)
        pump.add_sink(recorder.on_rows)
        pump.add_sink(hub.on_rows)
        # tuning: its own job thread and Dask cluster (started in the background), never the control process
        tuning = TuningService(sessions, settings.database_url, hub.broadcast, audit=audit_log)
        tuning.start()
        app.state.tuning = tuning
        runs.schedules = tuning.schedules
        recorder.start()
        pump.start()
        view: ArmView | None = None
        served = False  # a start that failed leaves the previous end's note as it was
        background: list[asyncio.Task[None]] = [asyncio.create_task(_beat(client))]
        try:
            # before serving, so the first Start is as prompt as the later ones; before the control process
            # too, whose heartbeat watch this GIL-holding compile could otherwise starve
            _say("loading the compiled kernels (compiled here if their cache is cold: scripts/setup.sh does it)")
            await asyncio.to_thread(runs.warm_up)
            if settings.viser_port:
                # loopback only: browsers reach it through /view3d/, signed in
                view = ArmView(view3d.LOOPBACK, settings.viser_port, lambda: pump.latest)
                await asyncio.to_thread(view.start)
            # A full collection holds the GIL, and with it the event loop that beats the heartbeat: do it
            # now, before there is a control process to watch the heartbeat, and freeze what it leaves
            gc.collect()
            gc.freeze()
            # in a worker thread: the event loop keeps beating the heartbeat while the process warms up
            _say(f"starting the control process: its warm-up, then the driver (up to {settings.start_timeout_s:g} s)")
            try:
                await asyncio.to_thread(client.start, settings.start_timeout_s)
            except ControlUnavailable as exc:
                print(f"pamlab: cannot start the control process: {exc}", file=sys.stderr, flush=True)
                end_process(client.process)  # a warm-up does not stop for SIGTERM: stopping it must not wait
                raise
            background.append(asyncio.create_task(runs.presence.run()))
            app.state.services = Services(
                settings,
                Tokens(users.secret(settings.secret_key, settings.secret_key_file), settings.token_minutes),
                users,
                PresetService(sessions),
                control,
                runs,
                hub,
                Health(client, pump, recorder, audit_log, hub, DatabaseProbe(sessions)),
                Tickets(),
            )
            print(f"pamlab: serving on http://{settings.host}:{settings.port}", file=sys.stderr, flush=True)
            if generated:
                _announce_admin_password(generated)
            served = True
            yield
        finally:
            if view is not None:
                view.stop()
            await asyncio.to_thread(client.stop)
            # stopped through its safe exit after serving: the next start need not hold (a start that failed
            # after an unclean end must not clear it: the one after it still holds)
            if served and not client.process.is_alive():
                try:
                    takeover.end(sessions)
                except DBAPIError:
                    log.exception("could not note the clean stop: the next start will hold")
                if settings.driver == "sim":
                    forget_arm(simulated_rig(settings))  # the next start finds the simulated arm at rest
            await asyncio.to_thread(tuning.stop)
            for task in background:
                task.cancel()
            pump.stop()
            recorder.stop()
            audit_log.stop()
            engine.dispose()

    app = FastAPI(
        title="pamlab",
        version="0.1.0",
        lifespan=lifespan,
        description="Operator control and tuning of a PAM heavy-lift arm.",
        docs_url=None,  # served below, from this service's own copy of Swagger UI
        redoc_url=None,  # ReDoc would come from a CDN, and /docs says the same
    )
    _serve_docs(app)
    app.include_router(routes.router, dependencies=[Depends(known_query_only)])
    app.include_router(ws.router)
    app.include_router(view3d.router)
    app.include_router(tuning_routes.router, dependencies=[Depends(known_query_only)], responses=errors(422))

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
        return JSONResponse({"detail": [{"loc": loc, "msg": exc.reason, "type": "value_error"}]}, status_code=422)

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
