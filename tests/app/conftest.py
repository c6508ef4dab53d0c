"""A real `pamlab serve` on free ports with a temporary database (SQLite, and PostgreSQL where CI has one)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

ADMIN_PASSWORD = "admin-secret-1"
PG_ENV = "PAMLAB_TEST_POSTGRES_URL"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    process: subprocess.Popen
    url: str
    database_url: str
    log: Path

    def token(self, username: str = "admin", password: str = ADMIN_PASSWORD) -> str:
        r = httpx.post(f"{self.url}/api/auth/token", data={"username": username, "password": password})
        r.raise_for_status()
        return r.json()["access_token"]

    def client(self, token: str | None = None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=10.0)

    def add_user(self, admin: httpx.Client, username: str, role: str) -> str:
        password = f"{username}-password"
        admin.post("/api/users", json={"username": username, "password": password, "role": role}).raise_for_status()
        return self.token(username, password)


def start_server(
    database_url: str,
    log: Path,
    port: int | None = None,
    viser_port: int = 0,
    env: dict[str, str] | None = None,
    tuning_cluster: bool = False,
) -> Server:
    """A `pamlab serve`; without `tuning_cluster` it starts no Dask cluster (PAMLAB_DASK_WORKERS=0): the
    cluster's three processes cost every other server test seconds of two cores at its start."""
    port = port or free_port()
    env = {
        **os.environ,
        "PAMLAB_ADMIN_PASSWORD": ADMIN_PASSWORD,
        "PAMLAB_VISER_PORT": str(viser_port),
        **({} if tuning_cluster else {"PAMLAB_DASK_WORKERS": "0"}),
        **(env or {}),
    }
    out = log.open("ab")
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--database-url", database_url],
        stdout=out,
        stderr=subprocess.STDOUT,
        env=env,
    )
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"pamlab serve exited: {log.read_text()[-3000:]}")
        try:
            if httpx.get(f"{url}/api/health", timeout=1.0).json()["ok"]:
                return Server(process, url, database_url, log)
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    process.kill()
    raise RuntimeError(f"pamlab serve did not come up: {log.read_text()[-3000:]}")


def stop_server(server: Server) -> int:
    if server.process.poll() is None:
        server.process.send_signal(signal.SIGINT)
        try:
            return server.process.wait(20)
        except subprocess.TimeoutExpired:
            server.process.kill()
            return -9
    return server.process.returncode


def _postgres_database() -> str | None:
    base = os.environ.get(PG_ENV)
    if not base:
        if os.environ.get("CI"):
            raise RuntimeError(f"CI must provide PostgreSQL in {PG_ENV}")
        return None
    import psycopg

    name = f"pamlab_test_{uuid.uuid4().hex[:8]}"
    admin_url = base.replace("postgresql+psycopg://", "postgresql://")
    with psycopg.connect(admin_url, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return base.rsplit("/", 1)[0] + f"/{name}"


@pytest.fixture(params=["sqlite", "postgresql"])
def database_url(request: pytest.FixtureRequest, tmp_path: Path) -> str:
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'pamlab.db'}"
    url = _postgres_database()
    if url is None:
        pytest.skip(f"no PostgreSQL here: set {PG_ENV} (CI does)")
    return url


@pytest.fixture
def server(database_url: str, tmp_path: Path) -> Iterator[Server]:
    srv = start_server(database_url, tmp_path / "serve.log")
    yield srv
    stop_server(srv)
