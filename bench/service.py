"""A `pamlab serve` for the service benchmarks: spawned on a free port with a temporary SQLite database,
waited for until it answers, signed in as admin, stopped (SIGINT, as Ctrl-C) at the end. The one place
the benches start the service (bench_loop, bench_identify, bench_tuning_service, bench_estop, bench_soak);
and the run they start on it (lift_run)."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx

PASSWORD = "bench-password"
START_LIMIT_S = 240.0  # a cold kernel cache on a loaded 2-core machine takes minutes (README "Run it")
STOP_LIMIT_S = 60.0
# a lift-hold-return admission lets through (docs/admission.md): the default one lifts faster than FF +
# fuzzy at 23 kg is admitted to, and a bench whose runs are refused measures an idle loop
LIFT = {
    "kind": "lift-hold-return",
    "rest_angle_deg": 10.0,
    "hold_angle_deg": 60.0,
    "rest_s": 0.5,
    "lift_s": 6.0,
    "hold_s": 1.0,
    "return_s": 6.0,
    "final_rest_s": 0.5,
}


def lift_run(controller: str, payload_kg: float) -> dict[str, object]:
    """The body of a run of LIFT, brought to its start on a positioning ramp."""
    return {"payload_kg": payload_kg, "controller": controller, "trajectory": LIFT, "position_rate_deg_s": 10.0}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Service:
    base: str
    token: str
    database_url: str
    log: Path  # the service's stderr

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"}

    def client(self, timeout: float = 30.0) -> httpx.Client:
        return httpx.Client(base_url=self.base, headers=self.headers, timeout=timeout)

    def status(self) -> dict[str, Any]:
        return httpx.get(f"{self.base}/api/status", headers=self.headers).json()

    def cluster(self, limit_s: float = START_LIMIT_S) -> dict[str, Any]:
        """The tuning cluster's status once it is ready (the service starts it after it answers)."""
        deadline = time.monotonic() + limit_s
        while not (cluster := httpx.get(f"{self.base}/api/tuning/cluster", headers=self.headers).json())["ready"]:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the tuning cluster was not ready within {limit_s:g} s: {cluster}")
            time.sleep(0.2)
        return cluster


@contextlib.contextmanager
def service(
    extra_env: dict[str, str] | None = None, tree: Path | None = None, realtime: bool | None = None
) -> Iterator[Service]:
    """A `pamlab serve` of the source tree `tree` (default: the current directory's), its environment
    this process's with extra_env on top; realtime True or False sets PAMLAB_REALTIME (the control
    process asks for SCHED_FIFO, or not), None leaves it to the environment."""
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    with tempfile.TemporaryDirectory() as tmp:
        database_url = f"sqlite:///{Path(tmp) / 'bench.db'}"
        log = Path(tmp) / "serve.log"
        env = {
            **os.environ,
            "PAMLAB_ADMIN_PASSWORD": PASSWORD,
            "PAMLAB_VISER_PORT": "0",
            **({} if realtime is None else {"PAMLAB_REALTIME": "1" if realtime else "0"}),
            **(extra_env or {}),
        }
        with log.open("wb") as stderr:
            server = subprocess.Popen(
                [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--database-url", database_url],
                env=env,
                cwd=tree,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
            )
        try:
            _wait_until_healthy(server, base, log)
            answer = httpx.post(f"{base}/api/auth/token", data={"username": "admin", "password": PASSWORD})
            answer.raise_for_status()
            yield Service(base, answer.json()["access_token"], database_url, log)
        finally:
            server.send_signal(signal.SIGINT)
            try:
                server.wait(STOP_LIMIT_S)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()


def _wait_until_healthy(server: subprocess.Popen[bytes], base: str, log: Path) -> None:
    deadline = time.monotonic() + START_LIMIT_S
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(f"pamlab serve exited {server.returncode}:\n{_tail(log)}")
        with contextlib.suppress(httpx.HTTPError, ValueError, KeyError):
            if httpx.get(f"{base}/api/health", timeout=1).json()["ok"]:
                return
        time.sleep(0.2)
    raise RuntimeError(f"pamlab serve did not answer within {START_LIMIT_S:g} s:\n{_tail(log)}")


def _tail(log: Path, lines: int = 20) -> str:
    return "\n".join(log.read_text(errors="replace").splitlines()[-lines:])
