"""`pamlab rig-emulator`: the emulated rig as a Modbus TCP device in a process of its own.

One thread runs the device: it steps the plant at its fixed rate from its own monotonic clock (a step is
due every 1/rate s whether or not anyone asks), and between steps it serves Modbus requests and the HTTP
endpoint's queue. If the process is held up it runs the missed steps at once, so plant time stays real
time; past MAX_CATCH_UP_S it drops the backlog and counts an overrun rather than fast-forwarding.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from types import FrameType
from typing import Any

from app.rig import registers as r
from app.rig.device import PayloadStep, RigDevice
from app.rig.http_control import BadRequest, ControlEndpoint, Request
from app.rig.modbus_server import ModbusTcpServer
from app.schemas.motion import PAYLOAD_MAX_KG
from pamcore.plant import PLANT_PRESETS, PlantParams
from pamcore.plant_file import plant_with_overrides

# pamcore's plant presets by name. rig-like arrives with pamcore's preset function (issue 8): then this
# becomes `"rig-like": rig_like_plant` (or pamcore.plant.PLANT_PRESETS itself).
PLANTS: dict[str, Callable[[], PlantParams]] = dict(PLANT_PRESETS)

MAX_CATCH_UP_S = 0.1


class ListenError(OSError):
    """A port the emulator was asked to listen on is taken or not allowed."""


def derive_http_port(port: int, http_port: int | None) -> int:
    """The HTTP endpoint's port: as given, or the Modbus port + 1 (any free one when the Modbus port is any
    free one, 0), so that two emulators on 5020 and 5030 do not both try 5021. Refuses the Modbus port
    itself, with a message naming both flags (ValueError)."""
    if http_port is None:
        if port == 0:
            return 0
        if port + 1 > 0xFFFF:
            raise ValueError(f"--http-port: --port {port} leaves no port above it for HTTP: give --http-port")
        return port + 1
    if http_port == port and port != 0:
        raise ValueError(f"--http-port: {http_port} is the Modbus --port too: give another (or leave it: --port + 1)")
    return http_port


@dataclass
class EmulatorConfig:
    host: str = "127.0.0.1"
    port: int = 5020
    http_port: int | None = 5021  # None: no HTTP endpoint (the command line derives it: derive_http_port)
    unit: int = 1
    plant: str = "paper-sim"
    plant_overrides: dict[str, Any] = field(default_factory=dict)  # a plant file's, on the preset
    payload_kg: float = 0.0
    payload_changes: list[PayloadStep] = field(default_factory=list)
    rest_angle_deg: float = 10.0
    rate_hz: float = 2000.0
    watchdog_ms: float = r.WATCHDOG_TIMEOUT_S * 1e3
    seed: int = 0
    latency_ms: float = 0.0
    jitter_ms: float = 0.0
    drop_probability: float = 0.0


class Emulator:
    def __init__(self, config: EmulatorConfig) -> None:
        self.config = config
        self.device = RigDevice(
            plant_with_overrides(PLANTS[config.plant](), config.plant_overrides),
            rest_angle_rad=math.radians(config.rest_angle_deg),
            payload_kg=config.payload_kg,
            rate_hz=config.rate_hz,
            seed=config.seed,
            watchdog_timeout_s=config.watchdog_ms / 1e3,
            payload_schedule=list(config.payload_changes),
        )
        self.device.faults.latency_s = config.latency_ms / 1e3
        self.device.faults.jitter_s = config.jitter_ms / 1e3
        self.device.faults.drop_probability = config.drop_probability
        try:
            self.server = ModbusTcpServer(
                self.device.bank,
                host=config.host,
                port=config.port,
                unit=config.unit,
                clock=time.monotonic,
                decide=self.device.deliver,
            )
        except OSError as exc:
            raise ListenError(f"--port: cannot listen on {config.host}:{config.port}: {exc}") from None
        try:
            self.http = ControlEndpoint("127.0.0.1", config.http_port) if config.http_port is not None else None
        except OSError as exc:
            self.server.close()
            raise ListenError(
                f"--http-port: cannot listen on 127.0.0.1:{config.http_port}: {exc} "
                "(the default is --port + 1: give another --http-port, or --no-http)"
            ) from None
        self.overruns = 0
        self.stopping = False

    def banner(self) -> str:
        host, port = self.server.address
        http = f"http://127.0.0.1:{self.http.address[1]}" if self.http else "off"
        return (
            f"rig-emulator ready: modbus {host}:{port} unit {self.config.unit}, http {http}, "
            f"plant {self.config.plant}, payload {self.config.payload_kg:g} kg, {self.config.rate_hz:g} Hz"
        )

    def run(self) -> None:
        dt = self.device.dt
        self.device.step(time.monotonic())  # the first step compiles or loads the plant kernel: before the clock
        start = time.monotonic()
        steps = 1
        while not self.stopping:
            now = time.monotonic()
            due = int((now - start) / dt) + 1 - steps
            if due * dt > MAX_CATCH_UP_S:
                self.overruns += 1
                steps += due - 1  # skip the backlog: the plant does not fast-forward through a stall
                due = 1
            for k in range(due):
                self.device.step(time.monotonic(), scan=k == due - 1)  # a catch-up burst is one scan
            steps += max(due, 0)
            if self.http is not None:
                for request in self.http.pending():
                    self._answer(request)
            wake = start + steps * dt
            reply_due = self.server.next_due()
            if reply_due is not None:
                wake = min(wake, reply_due)
            self.server.poll(wake - time.monotonic())

    def close(self) -> None:
        self.server.close()
        if self.http is not None:
            self.http.close()

    # -- HTTP -------------------------------------------------------------------------------------
    def _answer(self, request: Request) -> None:
        try:
            if request.method == "GET" and request.path == "/state":
                request.reply = self.state()
            elif request.method == "POST" and request.path == "/payload":
                self._set_payload(request.body)
                request.reply = self.state()
            elif request.method == "POST" and request.path == "/faults":
                self._set_faults(request.body)
                request.reply = self.state()
            else:
                request.status, request.reply = 404, {"error": f"no {request.method} {request.path}"}
                return
            request.status = 200
        except BadRequest as exc:
            request.status, request.reply = 400, {"error": str(exc)}
        finally:
            request.done.set()

    def state(self) -> dict[str, Any]:
        return {
            **self.device.state(),
            "requests": self.server.requests,
            "dropped": self.server.dropped,
            "clients": len(self.server.clients),
            "max_clients": self.server.max_clients,
            "connections_refused": self.server.refused,
            "overruns": self.overruns,
        }

    def _set_payload(self, body: dict[str, Any]) -> None:
        if "payload_kg" not in body:
            raise BadRequest("payload_kg: required")
        payload_kg = _number(body, "payload_kg", 0.0, PAYLOAD_MAX_KG) or 0.0
        ramp_s = _number(body, "ramp_s", 0.0, 60.0) or 0.0
        self.device.change_payload(payload_kg, ramp_s)

    def _set_faults(self, body: dict[str, Any]) -> None:
        unknown = set(body) - {
            "clear",
            "latency_ms",
            "jitter_ms",
            "drop_probability",
            "frozen",
            "spike_angle_deg",
            "spike_samples",
            "disconnect_s",
            "sensor_fault",
            "device_fault",
        }
        if unknown:
            raise BadRequest(f"unknown fault fields: {', '.join(sorted(unknown))}")
        f = self.device.faults
        if body.get("clear"):
            f.latency_s = f.jitter_s = f.drop_probability = f.spike_angle_rad = 0.0
            f.frozen, f.spike_samples_left = False, 0
            f.sensor_fault = f.device_fault = False  # their latched bits stay until a controller clears them
        if (v := _number(body, "latency_ms", 0.0, 10_000.0)) is not None:
            f.latency_s = v / 1e3
        if (v := _number(body, "jitter_ms", 0.0, 10_000.0)) is not None:
            f.jitter_s = v / 1e3
        if (v := _number(body, "drop_probability", 0.0, 1.0)) is not None:
            f.drop_probability = v
        for name in ("frozen", "sensor_fault", "device_fault"):
            if name in body:
                if not isinstance(body[name], bool):
                    raise BadRequest(f"{name}: true or false")
                setattr(f, name, body[name])
        if (v := _number(body, "spike_angle_deg", -180.0, 180.0)) is not None:
            f.spike_angle_rad = math.radians(v)
            f.spike_samples_left = int(_number(body, "spike_samples", 1, 100_000) or 1)
        if (v := _number(body, "disconnect_s", 0.0, 3600.0)) is not None:
            self.server.disconnect_all(refuse_s=v)
        self.device.latch_faults()  # in effect when the reply goes, as every change here


def _number(body: dict[str, Any], name: str, low: float, high: float) -> float | None:
    if name not in body:
        return None
    value = body[name]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise BadRequest(f"{name}: not a number")
    if not low <= value <= high:
        raise BadRequest(f"{name}: {value} is outside {low:g}..{high:g}")
    return float(value)


def _real_time() -> str:
    """A device keeps its own time whatever else the PC runs: SCHED_FIFO where the process may have it,
    one step below the control loop's, so the emulator cannot starve the controller it stands in front of."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(40))
    except (PermissionError, OSError) as exc:
        return f"default ({exc})"
    return "SCHED_FIFO 40"


def run_emulator(config: EmulatorConfig) -> None:
    """Serve until SIGINT or SIGTERM."""
    emulator = Emulator(config)

    def stop(signum: int, frame: FrameType | None) -> None:
        emulator.stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    emulator.device.step(time.monotonic())  # compiled or loaded at normal priority, before real time
    scheduling = _real_time()
    print(f"{emulator.banner()}, scheduling {scheduling}", flush=True)
    try:
        emulator.run()
    finally:
        emulator.close()
        print("rig-emulator stopped", file=sys.stderr, flush=True)
