"""The web process's services, built in one place (build), each given what it needs when it is made; then
joined to the control process's messages and telemetry (connect), started, served and stopped in order
(serving: the lifespan of the app create_app in app/main.py makes)."""

from __future__ import annotations

import asyncio
import gc
import logging
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from dataclasses import dataclass

from fastapi import FastAPI
from sqlalchemy import Engine
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

from app.api import view3d
from app.api.deps import Services
from app.auth import Tickets, Tokens
from app.children import end_process
from app.control.drivers import driver_preflight
from app.control.drivers.sim_memory import forget_arm, rig_for_database
from app.control.proc.process import LoopConfig
from app.control.shared.commands import Ack, Event, EventKind
from app.control.shared.ring import TelemetryRing
from app.control.shared.safety import Limits, State, Trip
from app.control.web.client import ControlClient, ControlUnavailable
from app.db.engine import make_engine, migrate, session_factory
from app.foxglove_live import FoxgloveLive
from app.rig.lock import RigBusy
from app.services import takeover
from app.services.audit import AuditLog
from app.services.control import ControlService
from app.services.health import DatabaseProbe, Health
from app.services.hub import TelemetryHub
from app.services.metrics import ServiceMetrics
from app.services.models import ModelService
from app.services.presence import PresenceWatch
from app.services.presets import PresetService
from app.services.recorder import Recorder
from app.services.replay import ReplayService
from app.services.runs import RunService, discard_ring, note_ring, previous_ring
from app.services.telemetry import TelemetryPump
from app.services.tuning import TuningService
from app.services.twin_residuals import TwinResiduals
from app.services.users import UserService
from app.settings import Settings
from app.view3d import ArmView

log = logging.getLogger("pamlab")
HEARTBEAT_PERIOD_S = 0.02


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


@dataclass
class Wired:
    """Every service of the web process, built, not yet started."""

    settings: Settings
    engine: Engine
    sessions: sessionmaker[Session]
    users: UserService
    generated_password: str | None  # the admin's, made at this first start: shown once
    previous: takeover.Takeover  # what the previous service left (its control process, its ring)
    client: ControlClient
    pump: TelemetryPump
    audit_log: AuditLog
    control: ControlService
    hub: TelemetryHub
    tuning: TuningService
    presence: PresenceWatch
    runs: RunService
    recorder: Recorder
    metrics: ServiceMetrics
    live: FoxgloveLive | None
    models: ModelService
    replays: ReplayService
    residuals: TwinResiduals

    def services(self) -> Services:
        """What the routes reach (app/api/deps.py)."""
        s = self.settings
        return Services(
            s,
            Tokens(self.users.secret(s.secret_key, s.secret_key_file), s.token_minutes),
            self.users,
            PresetService(self.sessions),
            self.control,
            self.runs,
            self.hub,
            Health(self.client, self.pump, self.recorder, self.audit_log, self.hub, DatabaseProbe(self.sessions)),
            Tickets(),
            self.models,
            self.replays,
        )


def build(settings: Settings, loop: asyncio.AbstractEventLoop) -> Wired:
    """The database (migrated, the admin made), then each service with what it needs; the control process
    begins latched when the previous service ended uncleanly (app/services/takeover.py)."""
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
    hub = TelemetryHub(loop, pump.health)
    # tuning: its own job thread and Dask cluster (started in the background), never the control process
    tuning = TuningService(sessions, settings.database_url, hub.broadcast, audit=audit_log)
    presence = PresenceWatch(settings.presence_timeout_s, control.current_run, control.hold)
    runs = RunService(sessions, control, dt, presence=presence, schedules=tuning.schedules)
    recorder = Recorder(sessions, dt, settings.telemetry_flush_s)
    metrics = ServiceMetrics(control, hub, recorder, audit_log, sessions)
    live = FoxgloveLive(settings.foxglove_port, dt) if settings.foxglove_port else None
    # the twin: fits on the tuning cluster (a fit the previous start left unfinished is marked failed here),
    # replays and the run list's residuals in threads of this process, never in the control process
    models = ModelService(sessions, audit_log, tuning.cluster_client)
    replays = ReplayService(sessions, dt, audit_log, runs.get)
    residuals = TwinResiduals(sessions, dt, busy=lambda: control.current_run() is not None, replays=replays)
    return Wired(
        settings, engine, sessions, users, generated, previous, client, pump, audit_log, control, hub, tuning,
        presence, runs, recorder, metrics, live, models, replays, residuals,
    )  # fmt: skip


def take_over(w: Wired) -> None:
    """What the previous service left: its runs marked, its control process stopped, its ring removed."""
    aborted = w.runs.mark_interrupted(previous_ring(w.sessions, w.client.ring.name))
    if aborted:
        log.warning("marked interrupted runs as aborted: %s", aborted)
    # its ring is read: now the previous control process leaves, before this start's opens the rig
    previous = w.previous
    if previous.orphan_pid is not None and not takeover.stop_orphan(previous.orphan_pid):
        raise RuntimeError(f"the previous control process (pid {previous.orphan_pid}) does not exit")
    if previous.previous_ring is not None:
        discard_ring(previous.previous_ring)


def connect(w: Wired) -> None:
    """Each service to the control process's messages and to the telemetry pump's rows."""
    client, pump, sessions = w.client, w.pump, w.sessions
    for listener in (w.control.on_message, w.recorder.on_message, w.hub.on_message, w.runs.on_message):
        client.add_listener(listener)

    def note_control(message: Event | Ack) -> None:
        if isinstance(message, Event) and message.kind == EventKind.READY:
            takeover.note_control(sessions, int(message.data["pid"]), client.ring.name)

    client.add_listener(note_control)

    def follow_ring(reader: TelemetryRing, _old: TelemetryRing | None) -> None:
        pump.switch_ring(reader)
        note_ring(sessions, reader.name)

    client.on_new_ring(follow_ring)
    pump.add_sink(w.recorder.on_rows)
    pump.add_sink(w.hub.on_rows)
    client.add_listener(w.metrics.on_message)
    pump.add_sink(w.metrics.on_rows)
    live = w.live
    if live is not None:  # started with the 3D view; fed from the pump thread, off the event loop
        client.add_listener(live.on_message)
        pump.add_sink(live.on_rows)
        w.metrics.foxglove_clients = lambda: live.relays


async def _beat(client: ControlClient) -> None:
    """The heartbeat comes from the event loop that serves the API: when the API is wedged, it stops."""
    while True:
        client.beat()
        await asyncio.sleep(HEARTBEAT_PERIOD_S)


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


@asynccontextmanager
async def serving(app: FastAPI, settings: Settings) -> AsyncIterator[None]:
    """Build, start, serve until the app stops, then stop everything in order."""
    try:
        driver_preflight(settings.driver, settings.driver_modules)
    except RigBusy as exc:  # before anything starts: a held rig is refused in a second, not after a warm-up
        print(f"pamlab: cannot start the control process: {exc}", file=sys.stderr, flush=True)
        raise
    w = build(settings, asyncio.get_running_loop())
    take_over(w)
    connect(w)
    app.state.metrics = w.metrics
    app.state.tuning = w.tuning
    w.tuning.start()
    w.recorder.start()
    w.pump.start()
    client, live, residuals = w.client, w.live, w.residuals
    view: ArmView | None = None
    served = False  # a start that failed leaves the previous end's note as it was
    background: list[asyncio.Task[None]] = [asyncio.create_task(_beat(client))]
    try:
        # before serving, so the first Start is as prompt as the later ones; before the control process
        # too, whose heartbeat watch this GIL-holding compile could otherwise starve
        _say("loading the compiled kernels (compiled here if their cache is cold: scripts/setup.sh does it)")
        await asyncio.to_thread(w.runs.warm_up)
        if live is not None:
            await asyncio.to_thread(live.start)  # loopback only: clients reach it through /ws/foxglove
            app.state.foxglove = live
        if settings.viser_port:
            # loopback only: browsers reach it through /view3d/, signed in
            pump = w.pump
            view = ArmView(view3d.LOOPBACK, settings.viser_port, lambda: pump.latest)
            await asyncio.to_thread(view.start)
        # A full collection holds the GIL, and with it the event loop that beats the heartbeat: do it
        # now, before there is a control process to watch the heartbeat, and freeze what it leaves
        gc.collect()
        gc.freeze()
        # in a worker thread: the event loop keeps beating the heartbeat while the process warms up
        _say(f"starting the control process: its warm-up, then the driver (up to {settings.start_timeout_s:g} s)")
        # named so that a segment left in /dev/shm can be traced to the start that made it
        _say(f"its shared memory: /dev/shm/{client.ring.name} and /dev/shm/{client.heartbeat.name}")
        try:
            await asyncio.to_thread(client.start, settings.start_timeout_s)
        except ControlUnavailable as exc:
            print(f"pamlab: cannot start the control process: {exc}", file=sys.stderr, flush=True)
            end_process(client.process)  # a warm-up does not stop for SIGTERM: stopping it must not wait
            raise
        background.append(asyncio.create_task(w.presence.run()))
        residuals.start()  # after the control process's start: its replays hold the GIL at times
        app.state.services = w.services()
        print(f"pamlab: serving on http://{settings.host}:{settings.port}", file=sys.stderr, flush=True)
        if w.generated_password:
            _announce_admin_password(w.generated_password)
        served = True
        yield
    finally:
        if view is not None:
            view.stop()
        if live is not None:
            live.stop()
        await asyncio.to_thread(client.stop)
        # stopped through its safe exit after serving: the next start need not hold (a start that failed
        # after an unclean end must not clear it: the one after it still holds)
        if served and not client.process.is_alive():
            try:
                takeover.end(w.sessions)
            except DBAPIError:
                log.exception("could not note the clean stop: the next start will hold")
            if settings.driver == "sim":
                forget_arm(simulated_rig(settings))  # the next start finds the simulated arm at rest
        await asyncio.to_thread(w.tuning.stop)
        for task in background:
            task.cancel()
        w.pump.stop()
        w.recorder.stop()
        if residuals.started:
            residuals.stop()
        w.audit_log.stop()
        w.engine.dispose()
