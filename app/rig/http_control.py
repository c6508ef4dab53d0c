"""The emulator's small HTTP endpoint on loopback: its state, payload changes and fault injection.

    GET  /state                      the device state (JSON)
    POST /payload  {"payload_kg": 23, "ramp_s": 2}
    POST /faults   {"latency_ms", "jitter_ms", "drop_probability", "frozen", "spike_angle_deg",
                    "spike_samples", "disconnect_s", "sensor_fault", "device_fault"}
                   (any subset; "clear": true first resets all)

The handler thread never touches the device: it queues the request and waits until the emulator's own
loop has applied it between two device cycles, so a reply means the change is in effect.
"""

from __future__ import annotations

import json
import queue
import threading
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

REPLY_TIMEOUT_S = 2.0


class BadRequest(ValueError):
    pass


@dataclass
class Request:
    method: str
    path: str
    body: dict[str, Any]
    done: threading.Event = field(default_factory=threading.Event)
    status: int = 500
    reply: dict[str, Any] = field(default_factory=dict)


class ControlEndpoint:
    def __init__(self, host: str, port: int) -> None:
        self.inbox: queue.Queue[Request] = queue.Queue()
        inbox = self.inbox

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self._handle({})

            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length") or 0)
                try:
                    body = json.loads(self.rfile.read(length) or b"{}")
                    if not isinstance(body, dict):
                        raise ValueError("the body must be a JSON object")
                except ValueError as exc:
                    self._send(400, {"error": str(exc)})
                    return
                self._handle(body)

            def _handle(self, body: dict[str, Any]) -> None:
                request = Request(self.command, self.path, body)
                inbox.put(request)
                if not request.done.wait(REPLY_TIMEOUT_S):
                    self._send(503, {"error": "the emulator loop did not answer"})
                    return
                self._send(request.status, request.reply)

            def _send(self, status: int, payload: dict[str, Any]) -> None:
                data = json.dumps(payload).encode()
                self.send_response(status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                self.end_headers()
                self.wfile.write(data)

            def log_message(self, format: str, *args: Any) -> None:
                pass  # the emulator's stdout is for its own lines

        self.server = ThreadingHTTPServer((host, port), Handler)
        self.server.daemon_threads = True
        self.address = self.server.server_address[:2]
        self._thread = threading.Thread(target=self.server.serve_forever, name="rig-http", daemon=True)
        self._thread.start()

    def pending(self) -> list[Request]:
        out = []
        while True:
            try:
                out.append(self.inbox.get_nowait())
            except queue.Empty:
                return out

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
