"""ControlClient: the one way the web process reaches the control process.

It spawns the process, beats the heartbeat, sends commands and waits for their acknowledgements, and
hands every event to the listeners (the recorder, the WebSocket hub).
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing as mp
import os
import queue
import threading
import time
import uuid
from collections.abc import Callable
from concurrent.futures import Future
from typing import Any

from app.control import commands as c
from app.control.process import LoopConfig, run
from app.control.ring import Heartbeat, TelemetryRing

HEARTBEAT_PERIOD_S = 0.005


class ControlUnavailable(RuntimeError):
    """The control process is not running or did not answer in time."""


class ControlClient:
    def __init__(self, config: LoopConfig) -> None:
        self.config = config
        self._ids = itertools.count(1)
        self._pending: dict[int, Future[c.Ack]] = {}
        self._lock = threading.Lock()
        self._listeners: list[Callable[[c.Event | c.Ack], None]] = []
        self._stop = threading.Event()
        self.ready_info: dict[str, Any] = {}
        self.process: Any = None
        token = uuid.uuid4().hex[:12]
        self.ring = TelemetryRing(f"pamlab-{token}-ring", slots=int(config.rate_hz * 16), create=True)
        self.heartbeat = Heartbeat(f"pamlab-{token}-hb", create=True)

    def add_listener(self, listener: Callable[[c.Event | c.Ack], None]) -> None:
        self._listeners.append(listener)

    def start(self, timeout_s: float = 120.0) -> None:
        self.heartbeat.beat(time.monotonic())
        ctx = mp.get_context("spawn")
        self._commands = ctx.Queue()
        self._out = ctx.Queue()
        ready = threading.Event()
        self._threads = [
            threading.Thread(target=self._beat, name="pamlab-heartbeat", daemon=True),
            threading.Thread(target=self._read_out, args=(ready,), name="pamlab-acks", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        # daemonic: should the web process exit without stopping it, the loop does not outlive it
        self.process = ctx.Process(
            daemon=True,
            target=run,
            name="pamlab-control",
            args=(self.config, self._commands, self._out, self.ring.name, self.heartbeat.name, os.getpid()),
        )
        self.process.start()
        deadline = time.monotonic() + timeout_s
        while not ready.wait(0.05):
            if not self.process.is_alive():
                raise ControlUnavailable(f"the control process exited with code {self.process.exitcode}")
            if time.monotonic() > deadline:
                raise ControlUnavailable("the control process did not start")

    def _beat(self) -> None:
        while not self._stop.is_set():
            self.heartbeat.beat(time.monotonic())
            time.sleep(HEARTBEAT_PERIOD_S)

    def _read_out(self, ready: threading.Event) -> None:
        while not self._stop.is_set():
            try:
                message = self._out.get(timeout=0.1)
            except queue.Empty:
                continue
            except (EOFError, OSError):
                return
            if isinstance(message, c.Ack):
                with self._lock:
                    future = self._pending.pop(message.id, None)
                if future is not None:
                    future.set_result(message)
            elif message.kind == "ready":
                self.ready_info = message.data
                ready.set()
            for listener in self._listeners:
                listener(message)

    def send(self, command: c.Command, timeout_s: float = 2.0) -> c.Ack:
        """Send a command and wait for the tick that applied (or refused) it."""
        if self.process is None or not self.process.is_alive():
            raise ControlUnavailable("the control process is not running")
        envelope = c.Envelope(next(self._ids), command)
        future: Future[c.Ack] = Future()
        with self._lock:
            self._pending[envelope.id] = future
        self._commands.put(envelope)
        try:
            return future.result(timeout_s)
        except TimeoutError:
            with self._lock:
                self._pending.pop(envelope.id, None)
            raise ControlUnavailable("the control process did not acknowledge in time") from None

    def reader(self) -> TelemetryRing:
        """A separate view of the ring for one reading thread."""
        return TelemetryRing(self.ring.name)

    @property
    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()

    def stop(self) -> None:
        if self.alive:
            with contextlib.suppress(ControlUnavailable):
                self.send(c.Shutdown(), timeout_s=2.0)
            self.process.join(5.0)
            if self.process.is_alive():
                self.process.terminate()
                self.process.join(2.0)
        self._stop.set()
        for thread in self._threads:
            thread.join(1.0)
        self.ring.close()
        self.heartbeat.close()
