"""ControlClient: the one way the web process reaches the control process.

It spawns the process, sends commands and waits for their acknowledgements, and hands every event to
the listeners (the recorder, the WebSocket hub, the control service). The heartbeat it carries is
beaten by the web process's event loop (app/wiring.py), so a wedged API stops it.

The control process's death is its concern too: a watcher thread sees it at once (the process's
sentinel), fails every command in flight, tells the listeners (a "control_lost" event, with the last
tick), and starts a fresh control process that begins latched in HOLD and never moves until an
operator resets and starts. Each process has its own queues and shared memory: a process killed in
the middle of a queue operation can leave that queue unusable.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing as mp
import multiprocessing.connection
import os
import queue
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any

from app.control.proc.process import Generation, LoopConfig, run
from app.control.shared import commands as c
from app.control.shared.estop_lane import EStopLane, Full
from app.control.shared.ring import INDEX, Heartbeat, TelemetryRing
from app.control.shared.safety import State, Trip

log = logging.getLogger("pamlab.control.client")
COMMAND_QUEUE = 64  # commands waiting for the loop; a full queue answers 503 at once
RESTARTS_PER_MINUTE = 5


class ControlUnavailable(RuntimeError):
    """The control process is not running, is busy beyond its queue, or did not answer in time."""

    def __init__(self, message: str, envelope_id: int | None = None) -> None:
        super().__init__(message)
        self.envelope_id = envelope_id  # set when the command was sent but not acknowledged in time


Listener = Callable[[c.Event | c.Ack], None]


@dataclass
class _Process:
    """One control process and what it alone uses."""

    process: Any
    commands: Any
    estops: EStopLane
    out: Any
    ring: TelemetryRing
    heartbeat: Heartbeat
    reader: threading.Thread | None = None
    ready: threading.Event = field(default_factory=threading.Event)
    exit_reason: str | None = None  # what the process said as it left, if it could
    open_run: int | None = None  # the run it had started (or was positioning the arm for) and not yet ended
    driver_info: dict[str, Any] = field(default_factory=dict)  # the driver's figures it last sent


@dataclass
class ThreadHealth:
    alive: bool
    listener_failures: int


class ControlClient:
    def __init__(self, config: LoopConfig, initial: Trip | None = None) -> None:
        """`initial`: the state the first control process begins latched in (a start after an unclean end
        of the previous service holds, app/services/takeover.py); None: IDLE on a simulator, HOLD on a rig."""
        self.config = config
        self._ctx = mp.get_context("spawn")
        self._ids = itertools.count(1)
        self._pending: dict[int, Future[c.Ack]] = {}
        self._lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._ring_listeners: list[Callable[[TelemetryRing, TelemetryRing | None], None]] = []
        self._stop = threading.Event()
        self._closing = False  # set by stop(): a process that exits from here on is not restarted
        self.ready_info: dict[str, Any] = {}
        self.down_reason: str | None = "not started"
        self.restarts = 0
        self._restart_times: deque[float] = deque()
        self.listener_failures = 0
        self._current = self._new_process(Generation(initial=initial))
        self._watcher: threading.Thread | None = None

    # -- set-up ---------------------------------------------------------------------------------------
    def add_listener(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def on_new_ring(self, callback: Callable[[TelemetryRing, TelemetryRing | None], None]) -> None:
        """callback(new reader, old ring or None): a restarted control process writes to a new ring."""
        self._ring_listeners.append(callback)

    @property
    def ring(self) -> TelemetryRing:
        return self._current.ring

    @property
    def heartbeat(self) -> Heartbeat:
        return self._current.heartbeat

    @property
    def process(self) -> Any:
        return self._current.process

    def _new_process(self, generation: Generation) -> _Process:
        token = uuid.uuid4().hex[:12]
        ring = TelemetryRing(f"pamlab-{token}-ring", slots=int(self.config.rate_hz * 16), create=True)
        heartbeat = Heartbeat(f"pamlab-{token}-hb", create=True)
        heartbeat.beat(time.monotonic())
        commands = self._ctx.Queue(COMMAND_QUEUE)
        estops = EStopLane()  # written by the request itself, no feeder thread (app/control/shared/estop_lane.py)
        out = self._ctx.Queue()
        # daemonic: should the web process exit without stopping it, the loop does not outlive it
        process = self._ctx.Process(
            daemon=True,
            target=run,
            name="pamlab-control",
            args=(self.config, commands, estops, out, ring.name, heartbeat.name, os.getpid(), generation),
        )
        return _Process(process, commands, estops, out, ring, heartbeat)

    def start(self, timeout_s: float = 120.0) -> None:
        self._launch(self._current, timeout_s)
        self._watcher = threading.Thread(target=self._watch, name="pamlab-control-watch", daemon=True)
        self._watcher.start()

    def _launch(self, proc: _Process, timeout_s: float) -> None:
        proc.reader = threading.Thread(target=self._read_out, args=(proc,), name="pamlab-acks", daemon=True)
        proc.reader.start()
        proc.process.start()
        deadline = time.monotonic() + timeout_s
        while not proc.ready.wait(0.05):
            proc.heartbeat.beat(time.monotonic())  # the event loop may not be beating yet
            if not proc.process.is_alive():
                proc.reader.join(3.0)  # it may have said why
                raise ControlUnavailable(
                    proc.exit_reason or f"the control process exited with code {proc.process.exitcode}"
                )
            if time.monotonic() > deadline:
                raise ControlUnavailable("the control process did not start")
        self.down_reason = None

    def beat(self) -> None:
        self._current.heartbeat.beat(time.monotonic())

    # -- messages from the control process ---------------------------------------------------------------
    def _read_out(self, proc: _Process) -> None:
        while not self._stop.is_set():
            try:
                message = proc.out.get(timeout=0.1)
            except queue.Empty:
                if proc.process.exitcode is not None:
                    return  # dead and drained
                continue
            except (EOFError, OSError):
                return
            except Exception:
                log.exception("unreadable message from the control process")
                continue
            if isinstance(message, c.Ack):
                if message.ok and "positioning" in message.applied and message.applied.get("run_id") is not None:
                    # the run is the loop's from here on: a death during its positioning ramp ends it too
                    proc.open_run = int(message.applied["run_id"])
                with self._lock:
                    future = self._pending.pop(message.id, None)
                if future is not None and not future.done():
                    future.set_result(message)
            elif message.kind == c.EventKind.READY:
                self.ready_info = message.data
                proc.ready.set()
            elif message.kind in (c.EventKind.EXITED, c.EventKind.START_FAILED):
                proc.exit_reason = str(message.data.get("reason"))
            elif message.kind == c.EventKind.RUN_STARTED:
                proc.open_run = message.run_id
            elif message.kind == c.EventKind.DRIVER_INFO:
                proc.driver_info = dict(message.data)
            elif message.kind in c.RUN_ENDS and message.run_id == proc.open_run:
                proc.open_run = None
            self._deliver(message)

    def _deliver(self, message: c.Event | c.Ack) -> None:
        for listener in list(self._listeners):
            try:
                listener(message)
            except Exception:  # one failing listener must not silence the others, nor this thread
                self.listener_failures += 1
                log.exception("listener %r failed on %s", listener, type(message).__name__)

    # -- the control process's death ----------------------------------------------------------------------
    def _watch(self) -> None:
        while not self._stop.is_set():
            proc = self._current
            multiprocessing.connection.wait([proc.process.sentinel], timeout=0.2)
            if self._closing or proc.process.is_alive():
                continue
            self._on_death(proc)
            if self.down_reason is not None:
                return  # not restarted: stays down, and says why

    def _on_death(self, proc: _Process) -> None:
        code = proc.process.exitcode
        # what it managed to say before it went comes first (its own run end, its reason)
        if proc.reader is not None:
            proc.reader.join(3.0)
        if proc.exit_reason is not None:
            reason = f"the control process exited: {proc.exit_reason}"
        else:
            reason = f"the control process died (exit code {code})"
        self.down_reason = reason
        log.error("%s", reason)
        with self._lock:
            pending, self._pending = self._pending, {}
        for future in pending.values():
            if not future.done():
                future.set_exception(ControlUnavailable(reason))
        last = proc.ring.latest()
        last_tick = int(last[INDEX["tick"]]) if last is not None else -1
        last_seq = int(last[INDEX["seq"]]) if last is not None else 0
        run_id = proc.open_run
        self._deliver(
            c.Event(
                c.EventKind.CONTROL_LOST,
                last_tick + 1,
                time.time(),
                "system",
                run_id,
                {"reason": reason, "exit_code": code, "last_tick": last_tick},
            )
        )
        if run_id is not None:
            driver = proc.driver_info or self.ready_info.get("driver", {})  # as the dead process last sent them
            self._deliver(
                c.Event(
                    c.EventKind.RUN_ENDED,
                    last_tick + 1,
                    time.time(),
                    "system",
                    run_id,
                    {"status": "aborted", "reason": reason, "driver": driver},  # every run end carries them
                )
            )
        now = time.monotonic()
        while self._restart_times and now - self._restart_times[0] > 60.0:
            self._restart_times.popleft()
        if len(self._restart_times) >= RESTARTS_PER_MINUTE:
            self.down_reason = f"{reason}; {RESTARTS_PER_MINUTE} restarts within a minute: not restarting again"
            log.error("%s", self.down_reason)
            return
        self._restart_times.append(now)
        initial = Trip(State.HOLD, f"restarted after {reason}: reset, then lower or start")
        fresh = self._new_process(Generation(last_tick + 1, last_seq, initial))
        old = self._current
        self._current = fresh
        for callback in self._ring_listeners:
            try:
                callback(TelemetryRing(fresh.ring.name), old.ring)
            except Exception:
                log.exception("ring switch failed")
        try:
            self._launch(fresh, 120.0)
        except ControlUnavailable as exc:
            self.down_reason = f"{reason}; the restart failed: {exc}"
            log.error("%s", self.down_reason)
            return
        self.restarts += 1
        self._deliver(
            c.Event(
                c.EventKind.CONTROL_RESTARTED,
                last_tick + 1,
                time.time(),
                "system",
                None,
                {"reason": reason, "restarts": self.restarts, "state": State.HOLD.name},
            )
        )
        _release(old)

    # -- commands ---------------------------------------------------------------------------------------
    def submit(self, command: c.Command) -> tuple[int, Future[c.Ack]]:
        """Queue a command without waiting; e-stops go on their own lane, ahead of everything else."""
        proc = self._current
        reason = self.unavailable_reason()
        if reason is not None:
            raise ControlUnavailable(reason)
        envelope = c.Envelope(next(self._ids), command)
        future: Future[c.Ack] = Future()
        with self._lock:
            self._pending[envelope.id] = future
        try:
            if isinstance(command, c.EStop):
                proc.estops.send(envelope)
            else:
                proc.commands.put_nowait(envelope)
        except (queue.Full, Full) as exc:
            with self._lock:
                self._pending.pop(envelope.id, None)
            reason = str(exc) if isinstance(exc, Full) else "the control process is busy: its command queue is full"
            raise ControlUnavailable(reason) from None
        return envelope.id, future

    def send(self, command: c.Command, timeout_s: float = 2.0) -> c.Ack:
        """Send a command and wait for the tick that applied (or refused) it."""
        envelope_id, future = self.submit(command)
        try:
            return future.result(timeout_s)
        except TimeoutError:
            self.forget(envelope_id)
            raise ControlUnavailable("the control process did not acknowledge in time", envelope_id) from None

    def forget(self, envelope_id: int) -> None:
        with self._lock:
            self._pending.pop(envelope_id, None)

    def reader(self) -> TelemetryRing:
        """A separate view of the ring for one reading thread."""
        return TelemetryRing(self._current.ring.name)

    @property
    def alive(self) -> bool:
        return self.down_reason is None and self._current.process.is_alive()

    def unavailable_reason(self) -> str | None:
        """Why commands cannot go through now, or None; true from the moment the process is gone, before
        the watcher has taken note."""
        if self.down_reason is not None:
            return self.down_reason
        proc = self._current.process
        if not proc.is_alive():
            return f"the control process died (exit code {proc.exitcode})"
        return None

    def threads(self) -> dict[str, ThreadHealth]:
        reader = self._current.reader
        watcher = self._watcher
        return {
            "ack_reader": ThreadHealth(reader is not None and reader.is_alive(), self.listener_failures),
            "control_watch": ThreadHealth(watcher is not None and watcher.is_alive(), 0),
        }

    def stop(self) -> None:
        self._closing = True
        proc = self._current
        if proc.process.is_alive():
            with contextlib.suppress(ControlUnavailable):
                self.send(c.Shutdown(), timeout_s=2.0)
            proc.process.join(5.0)
            if proc.process.is_alive():
                proc.process.terminate()  # SIGTERM: the loop leaves through its safe exit
                proc.process.join(2.0)
        self._stop.set()
        if self._watcher is not None:
            self._watcher.join(1.0)
        if proc.reader is not None:
            proc.reader.join(1.0)
        code = proc.process.exitcode
        if code is not None and code < 0:
            _release(proc)  # killed (a failed start's warm-up is): it could not unlink its shared memory itself
        else:
            proc.ring.close()
            proc.heartbeat.close()
            proc.estops.close()


def _release(proc: _Process) -> None:
    """The shared memory of a dead control process (which could not unlink it itself), and its e-stop lane."""
    for segment in (proc.ring, proc.heartbeat):
        with contextlib.suppress(Exception):
            segment.close(unlink=True)
    proc.estops.close()
