"""GET /metrics: the service's figures in the Prometheus text format (prometheus-client), for Grafana.

Each app has its own CollectorRegistry (never the library's global one, which would mix the figures of
several apps in one process). Most figures are read at the scrape from the parts that keep them (loop
health from the pump's window, clients and backlogs from the hub, recorder and audit log, runs from the
database); what nothing else counts is counted here: trips by cause (from the state events) and the
loop's overruns and ticks since the start (from the telemetry, in the pump thread: a sum per batch).

Units are SI and in the names (`_seconds`), as Prometheus asks; `_total` names are counters since the web
process started.
"""

from __future__ import annotations

import hmac
import ipaddress
import re
import threading
from collections import Counter
from collections.abc import Callable, Iterator

import numpy as np
from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from sqlalchemy import func, select
from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal, role_at_least
from app.control.shared import commands as c
from app.control.shared.ring import INDEX
from app.control.shared.safety import LATCHED, State
from app.db import models as m
from app.services.audit import AuditLog
from app.services.control import ControlService
from app.services.hub import TelemetryHub
from app.services.recorder import Recorder

CONTENT_TYPE = "text/plain; version=0.0.4; charset=utf-8"
RUN_STATUSES = ("pending", "running", "completed", "stopped", "aborted", "failed")
LATCHED_NAMES = frozenset(s.name for s in LATCHED)
# a trip's reason is free text (figures, names): its cause is one of these, so that the label stays a
# short list; the first pattern that matches names it
CAUSES = (
    ("estop", re.compile(r"^e-stop by ")),
    ("heartbeat", re.compile(r"heartbeat lost|web process gone")),
    ("overruns", re.compile(r"loop overruns in a row")),
    ("over_speed", re.compile(r"^over-speed")),
    ("following_error", re.compile(r"^following error")),
    ("sensor_stale", re.compile(r"^sensor stale")),
    ("controller_output", re.compile(r"non-finite controller output")),
    ("restart", re.compile(r"^restarted after|^the service started on a rig")),
    ("reading", re.compile(r"angle|pressure|reading|out of range|not finite", re.IGNORECASE)),
)


def trip_cause(reason: str, actor: str) -> str:
    for cause, pattern in CAUSES:
        if pattern.search(reason):
            return cause
    return "operator" if actor not in ("supervisor", "control") else "other"


class ServiceMetrics(Collector):
    def __init__(
        self,
        control: ControlService,
        hub: TelemetryHub,
        recorder: Recorder,
        audit_log: AuditLog,
        sessions: sessionmaker[Session],
    ) -> None:
        self._control = control
        self._hub = hub
        self._recorder = recorder
        self._audit = audit_log
        self._sessions = sessions
        self._lock = threading.Lock()
        self._trips: Counter[tuple[str, str]] = Counter()
        self._overruns = 0
        self._ticks = 0
        self.foxglove_clients: Callable[[], int] = lambda: 0
        self.registry = CollectorRegistry(auto_describe=False)
        self.registry.register(self)

    # ack thread
    def on_message(self, message: c.Ack | c.Event) -> None:
        if isinstance(message, c.Event) and message.kind == "state" and message.data.get("new") in LATCHED_NAMES:
            cause = trip_cause(str(message.data.get("reason", "")), message.actor)
            with self._lock:
                self._trips[(str(message.data["new"]), cause)] += 1

    # pump thread
    def on_rows(self, rows: np.ndarray) -> None:
        overruns = int(np.count_nonzero(rows[:, INDEX["overrun"]]))
        with self._lock:
            self._overruns += overruns
            self._ticks += len(rows)

    def render(self) -> bytes:
        return generate_latest(self.registry)

    def describe(self) -> list[Metric]:
        return []  # read at each scrape: nothing to describe at registration (which would scrape)

    def collect(self) -> Iterator[Metric]:
        yield from self._loop()
        yield from self._safety()
        yield from self._clients()
        yield from self._backlogs()
        yield from self._runs()

    def _loop(self) -> Iterator[Metric]:
        health = self._control.pump.health()
        window = GaugeMetricFamily(
            "pamlab_loop_window_ticks", "ticks the loop's period and exec-time quantiles are taken over"
        )
        window.add_metric([], health.get("window_ticks", 0))
        yield window
        for key, name, what in (
            ("period_error_ms", "pamlab_loop_period_error_seconds", "|tick start - its schedule|"),
            ("exec_time_ms", "pamlab_loop_exec_time_seconds", "the tick's execution time"),
        ):
            family = GaugeMetricFamily(
                name, f"{what} over the window, by quantile (1: the largest)", labels=["quantile"]
            )
            for quantile, stat in (("0.5", "p50"), ("0.99", "p99"), ("1", "max")):
                if key in health:
                    family.add_metric([quantile], health[key][stat] * 1e-3)
            yield family
        recent = GaugeMetricFamily("pamlab_loop_window_overruns", "late ticks within the window")
        recent.add_metric([], health.get("overruns", 0))
        yield recent
        with self._lock:
            overruns, ticks = self._overruns, self._ticks
        yield _counter("pamlab_loop_overruns", "late ticks since the start", overruns)
        yield _counter("pamlab_loop_ticks", "ticks read from the telemetry ring since the start", ticks)
        yield _counter(
            "pamlab_telemetry_dropped", "ring rows lost to the writer lapping the reader", self._control.pump.dropped
        )

    def _safety(self) -> Iterator[Metric]:
        state = self._control.state()
        family = GaugeMetricFamily("pamlab_state", "the safety state (1 for the current one)", labels=["state"])
        for s in State:
            family.add_metric([s.name], 1.0 if s == state else 0.0)
        yield family
        trips = CounterMetricFamily(
            "pamlab_trips", "latched trips (HOLD, ESTOP, FAULT) since the start, by cause", labels=["state", "cause"]
        )
        with self._lock:
            counted = sorted(self._trips.items())
        for (tripped, cause), count in counted:
            trips.add_metric([tripped, cause], count)
        yield trips
        client = self._control.client
        up = GaugeMetricFamily("pamlab_control_process_up", "1 while the control process runs")
        up.add_metric([], 1.0 if client.alive else 0.0)
        yield up
        yield _counter("pamlab_control_restarts", "restarts of the control process", client.restarts)

    def _clients(self) -> Iterator[Metric]:
        clients = GaugeMetricFamily("pamlab_websocket_clients", "connected WebSocket clients", labels=["socket"])
        clients.add_metric(["telemetry"], self._hub.count)
        clients.add_metric(["foxglove"], self.foxglove_clients())
        yield clients
        yield _counter(
            "pamlab_websocket_slow_clients_closed",
            "clients closed for reading too slowly",
            self._hub.slow_clients_closed,
        )

    def _backlogs(self) -> Iterator[Metric]:
        queues = self._hub.queues()
        depth = GaugeMetricFamily(
            "pamlab_websocket_queue_messages", "messages waiting in the clients' queues", labels=["stat"]
        )
        depth.add_metric(["max"], max((q for q, _ in queues), default=0))
        depth.add_metric(["sum"], sum(q for q, _ in queues))
        yield depth
        dropped = GaugeMetricFamily(
            "pamlab_websocket_dropped_messages", "messages dropped from the queues of the connected clients"
        )
        dropped.add_metric([], sum(d for _, d in queues))
        yield dropped
        recorder = GaugeMetricFamily("pamlab_recorder_backlog", "what waits to be stored", labels=["kind"])
        for kind, count in self._recorder.backlog.items():
            recorder.add_metric([kind], count)
        yield recorder
        audit = GaugeMetricFamily("pamlab_audit_backlog", "audit rows queued while the database refuses them")
        audit.add_metric([], self._audit.backlog)
        yield audit

    def _runs(self) -> Iterator[Metric]:
        """Runs by status; while the database does not answer, none (and pamlab_database_up 0): a scrape
        answers most when something is down."""
        up = GaugeMetricFamily("pamlab_database_up", "1 while the database answers the scrape's query")
        family = GaugeMetricFamily("pamlab_runs", "runs in the database, by status", labels=["status"])
        try:
            with self._sessions() as session:
                counts = dict(session.execute(select(m.Run.status, func.count()).group_by(m.Run.status)).all())
        except DBAPIError:
            up.add_metric([], 0.0)
            yield up
            yield family
            return
        up.add_metric([], 1.0)
        yield up
        for run_status in sorted({*RUN_STATUSES, *counts}):
            family.add_metric([run_status], counts.get(run_status, 0))
        yield family


def _counter(name: str, documentation: str, value: float) -> CounterMetricFamily:
    family = CounterMetricFamily(name, documentation)
    family.add_metric([], value)
    return family


def is_loopback(host: str | None) -> bool:
    if not host:
        return False
    try:
        address = ipaddress.ip_address(host)
    except ValueError:
        return False
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        address = address.ipv4_mapped
    return address.is_loopback


class Refused(Exception):
    def __init__(self, status_code: int, reason: str) -> None:
        super().__init__(reason)
        self.status_code = status_code
        self.reason = reason


def check_access(
    authorization: str,
    client_host: str | None,
    metrics_token: str | None,
    principal: Callable[[str], Principal],
) -> str:
    """Who reads the metrics: the metrics token from loopback, or a signed-in admin (`principal` checks a
    bearer token as the API does, raising Refused). Refused (401, 403) for anyone else."""
    scheme, _, credential = authorization.partition(" ")
    if scheme.lower() != "bearer" or not credential:
        raise Refused(401, "sign in as an admin, or send the metrics token from loopback")
    if metrics_token is not None and hmac.compare_digest(credential.encode(), metrics_token.encode()):
        if not is_loopback(client_host):
            raise Refused(403, "the metrics token is taken from loopback only")
        return "metrics token"
    user = principal(credential)
    if not role_at_least(user.role, "admin"):
        raise Refused(403, f"needs the admin role; {user.username} is {user.role}")
    return user.username
