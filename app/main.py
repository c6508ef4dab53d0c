"""The web process: FastAPI app, its start-up (database, admin, control process, pump, recorder) and
shutdown, error mapping and the request-size limit."""

from __future__ import annotations

import asyncio
import gc
import json
import logging
import sys
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from app.api import routes, ws
from app.api import tuning as tuning_routes
from app.api.deps import Services
from app.auth import Tokens
from app.control.client import ControlClient, ControlUnavailable
from app.control.process import LoopConfig
from app.control.ring import TelemetryRing
from app.control.supervisor import Limits
from app.db.engine import make_engine, migrate, session_factory
from app.services.audit import AuditLog
from app.services.control import ControlService
from app.services.errors import Conflict, Invalid, NotFound
from app.services.health import Health
from app.services.hub import TelemetryHub
from app.services.presence import PresenceWatch
from app.services.recorder import Recorder
from app.services.runs import RunService, note_ring, previous_ring
from app.services.telemetry import TelemetryPump
from app.services.tuning import TuningService
from app.services.users import PresetService, UserService
from app.settings import Settings
from app.simulation import json_safe
from app.view3d import ArmView

log = logging.getLogger("pamlab")
STATIC = Path(__file__).resolve().parents[1] / "static"
HEARTBEAT_PERIOD_S = 0.02


async def _beat(client: ControlClient) -> None:
    """The heartbeat comes from the event loop that serves the API: when the API is wedged, it stops."""
    while True:
        client.beat()
        await asyncio.sleep(HEARTBEAT_PERIOD_S)


def loop_config(settings: Settings) -> LoopConfig:
    dt = 1.0 / settings.control_rate_hz
    return LoopConfig(
        rate_hz=settings.control_rate_hz,
        driver=settings.driver,
        seed=settings.sim_seed,
        rest_angle_deg=settings.rest_angle_deg,
        plant=settings.sim_plant,
        realtime=settings.realtime,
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
    """413 for a request body over the limit, declared or streamed."""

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
        seen = 0

        async def limited() -> dict[str, Any]:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.limit:
                raise _TooLarge
            return message

        try:
            await self.app(scope, limited, send)
        except _TooLarge:
            await _too_large(send, self.limit)


class _TooLarge(Exception):
    pass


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


def _echo(value: Any) -> Any:
    cleaned = json_safe(value)
    try:
        json.dumps(cleaned, allow_nan=False)
    except (TypeError, ValueError):
        return repr(value)[:200]
    return cleaned


def create_app(settings: Settings) -> FastAPI:
    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        migrate(settings.database_url)
        engine = make_engine(settings.database_url)
        sessions = session_factory(engine)
        users = UserService(sessions)
        generated = users.ensure_admin(settings.admin_password)
        if generated:
            print(f"pamlab: created user 'admin' with password {generated} (shown once)", file=sys.stderr, flush=True)
        dt = 1.0 / settings.control_rate_hz
        client = ControlClient(loop_config(settings))
        pump = TelemetryPump(client.reader(), settings.control_rate_hz)
        audit = AuditLog(sessions)
        control = ControlService(client, pump, sessions, settings.rest_angle_deg, settings.viser_port, audit)
        runs = RunService(sessions, control, dt)
        runs.presence = PresenceWatch(settings.presence_timeout_s, control.current_run, control.hold)
        aborted = runs.mark_interrupted(previous_ring(sessions, client.ring.name))
        if aborted:
            log.warning("marked interrupted runs as aborted: %s", aborted)
        recorder = Recorder(sessions, dt, settings.telemetry_flush_s)
        hub = TelemetryHub(asyncio.get_running_loop(), pump.health)
        for listener in (control.on_message, recorder.on_message, hub.on_message, runs.on_message):
            client.add_listener(listener)

        def follow_ring(reader: TelemetryRing, _old: TelemetryRing | None) -> None:
            pump.switch_ring(reader)
            note_ring(sessions, reader.name)

        client.on_new_ring(follow_ring)
        pump.add_sink(recorder.on_rows)
        pump.add_sink(hub.on_rows)
        # tuning: its own job thread and Dask cluster (started in the background), never the control process
        tuning = TuningService(sessions, settings.database_url, hub.broadcast, audit=audit)
        tuning.start()
        app.state.tuning = tuning
        recorder.start()
        pump.start()
        view: ArmView | None = None
        background: list[asyncio.Task[None]] = [asyncio.create_task(_beat(client))]
        try:
            # in a worker thread: the event loop keeps beating the heartbeat while the process warms up
            await asyncio.to_thread(client.start)
            background.append(asyncio.create_task(runs.presence.run()))
            if settings.viser_port:
                view = ArmView(settings.host, settings.viser_port, lambda: pump.latest)
                view.start()
            app.state.services = Services(
                settings,
                Tokens(users.secret(settings.secret_key), settings.token_minutes),
                users,
                PresetService(sessions),
                control,
                runs,
                hub,
                Health(client, pump, recorder, audit, hub),
            )
            # keep full collections short: they hold the GIL, and with it the heartbeat thread
            gc.collect()
            gc.freeze()
            print(f"pamlab: serving on http://{settings.host}:{settings.port}", file=sys.stderr, flush=True)
            yield
        finally:
            if view is not None:
                view.stop()
            await asyncio.to_thread(client.stop)
            await asyncio.to_thread(tuning.stop)
            for task in background:
                task.cancel()
            pump.stop()
            recorder.stop()
            audit.stop()
            engine.dispose()

    app = FastAPI(
        title="pamlab",
        version="0.1.0",
        lifespan=lifespan,
        description="Operator control and tuning of a PAM heavy-lift arm.",
    )
    app.include_router(routes.router)
    app.include_router(ws.router)
    app.include_router(tuning_routes.router)

    @app.exception_handler(RequestValidationError)
    async def _unprocessable(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # the offending input may itself be NaN or infinity, which strict JSON cannot carry back
        errors = [
            {"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"], "input": _echo(e.get("input"))}
            for e in exc.errors()
        ]
        return JSONResponse({"detail": errors}, status_code=422)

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

    @app.exception_handler(ControlUnavailable)
    async def _unavailable(_request: Request, exc: ControlUnavailable) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=503)

    if (STATIC / "index.html").exists():
        app.mount("/", StaticFiles(directory=STATIC, html=True), name="panel")
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)
    return app
