"""`pamlab rig-emulator` started as a real separate process on free localhost ports (tests, bench, HIL)."""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import urllib.request
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
BANNER = re.compile(r"modbus (?P<host>[\d.]+):(?P<port>\d+) .*http (?:http://127\.0\.0\.1:(?P<http>\d+)|off)")
START_TIMEOUT_S = 60.0  # a loaded machine, and numba loading its cache


@dataclass
class EmulatorProcess:
    process: subprocess.Popen[str]
    port: int
    http_port: int

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    def http(self, method: str, path: str, body: dict[str, Any] | None = None) -> dict[str, Any]:
        data = json.dumps(body).encode() if body is not None else None
        request = urllib.request.Request(f"http://127.0.0.1:{self.http_port}{path}", data=data, method=method)
        with urllib.request.urlopen(request, timeout=10) as reply:
            result: dict[str, Any] = json.loads(reply.read())
        return result

    def state(self) -> dict[str, Any]:
        return self.http("GET", "/state")

    def faults(self, **faults: Any) -> dict[str, Any]:
        return self.http("POST", "/faults", faults)

    def kill(self) -> None:
        self.process.send_signal(signal.SIGKILL)
        self.process.wait(10)

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()
        if self.process.stdout is not None:
            self.process.stdout.close()


def start_emulator(*args: str, log: Path | None = None) -> EmulatorProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    stderr = log.open("ab") if log is not None else subprocess.DEVNULL
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "rig-emulator", "--port", "0", "--http-port", "0", *args],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
    )
    assert process.stdout is not None
    ready, _, _ = select.select([process.stdout], [], [], START_TIMEOUT_S)
    line = process.stdout.readline() if ready else ""
    match = BANNER.search(line)
    if match is None:
        process.kill()
        process.wait(10)
        raise RuntimeError(f"the emulator did not start (exit {process.poll()}): {line!r}")
    return EmulatorProcess(process, int(match["port"]), int(match["http"] or 0))
