"""The web process: FastAPI app, its start-up (database, admin, control process, pump, recorder) and
shutdown, error mapping and the request-size limit."""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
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

from app.api import routes, view3d, ws
from app.api import tuning as tuning_routes
from app.api.deps import Services
from app.auth import Tickets, Tokens
from app.children import end_process
from app.control.drivers.sim_memory import forget_arm, rig_for_database
from app.control.proc.process import LoopConfig
from app.control.shared.commands import Ack, Event, EventKind
from app.control.shared.ring import TelemetryRing
from app.control.shared.safety import Limits, State, Trip
from app.control.web.client import ControlClient, ControlUnavailable
from app.db.engine import make_engine, migrate, session_factory
from app.json_safe import json_safe
from app.middleware import AuditGuard, BodyLimit, LastResort, SecurityHeaders
from app.pages import PanelMount, known_query_only, serve_docs
from app.schemas.api import errors
from app.services import takeover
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
            if isinstance(message, Event) and message.kind == EventKind.READY:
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
    serve_docs(app)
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
