"""GET /metrics on a real service: who may read it, and what it says, parsed with prometheus-client's own
parser."""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import pytest
import websockets
from prometheus_client.parser import text_string_to_metric_families

from tests.app.conftest import Server, start_server, stop_server
from tests.support.wait import wait_for

METRICS_TOKEN = "metrics-token-for-the-test-0123"
# a short run that holds where the arm rests: admitted whatever the motion limits
STEPS = {"initial_angle_deg": 10.0, "steps": [{"time_s": 0.5, "angle_deg": 10.0}], "duration_s": 2.0}
RUN = {"payload_kg": 10, "controller": "pid", "trajectory": {"kind": "steps", **STEPS}}


@pytest.fixture(scope="module")
def metrics_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder: Path = tmp_path_factory.mktemp("metrics")
    srv = start_server(
        f"sqlite:///{folder / 'pamlab.db'}", folder / "serve.log", env={"PAMLAB_METRICS_TOKEN": METRICS_TOKEN}
    )
    yield srv
    stop_server(srv)


def scrape(client: httpx.Client) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    answer = client.get("/metrics")
    assert answer.status_code == 200, answer.text
    assert answer.headers["content-type"].startswith("text/plain")
    return {
        (sample.name, tuple(sorted(sample.labels.items()))): sample.value
        for family in text_string_to_metric_families(answer.text)
        for sample in family.samples
    }


def value(samples: dict, name: str, **labels: str) -> float:
    return samples[(name, tuple(sorted(labels.items())))]


def scrape_until(client: httpx.Client, holds: Callable[[dict], bool], timeout_s: float) -> dict:
    """The first scrape for which `holds` is true."""
    found: list[dict] = []

    def check() -> bool:
        found.append(scrape(client))
        return holds(found[-1])

    wait_for(check, timeout_s, period_s=0.2)
    return found[-1]


def test_only_an_admin_or_the_metrics_token_reads_the_metrics(metrics_server: Server):
    admin = metrics_server.client(metrics_server.token())
    viewer = metrics_server.client(metrics_server.add_user(admin, "meg-viewer", "viewer"))
    operator = metrics_server.client(metrics_server.add_user(admin, "meg-operator", "operator"))
    assert metrics_server.client().get("/metrics").status_code == 401
    assert metrics_server.client("not-the-token").get("/metrics").status_code == 401
    assert viewer.get("/metrics").status_code == 403
    assert operator.get("/metrics").status_code == 403
    assert admin.get("/metrics").status_code == 200
    by_token = metrics_server.client(METRICS_TOKEN).get("/metrics")  # this test is on loopback
    assert by_token.status_code == 200 and "pamlab_state" in by_token.text
    assert by_token.headers["cache-control"] == "no-store"


def test_the_scrape_parses_and_counts_clients_runs_and_trips(metrics_server: Server):
    admin = metrics_server.client(metrics_server.token())
    prometheus = metrics_server.client(METRICS_TOKEN)
    samples = scrape_until(prometheus, lambda s: value(s, "pamlab_loop_window_ticks") >= 1000, 30)
    assert value(samples, "pamlab_state", state="IDLE") == 1.0
    assert sum(v for (name, _), v in samples.items() if name == "pamlab_state") == 1.0
    assert value(samples, "pamlab_control_process_up") == 1.0
    for signal in ("pamlab_loop_period_error_seconds", "pamlab_loop_exec_time_seconds"):
        p50, p99, largest = (value(samples, signal, quantile=q) for q in ("0.5", "0.99", "1"))
        assert 0.0 <= p50 <= p99 <= largest < 1.0, (signal, p50, p99, largest)
    assert value(samples, "pamlab_loop_ticks_total") >= value(samples, "pamlab_loop_window_ticks")
    assert value(samples, "pamlab_loop_overruns_total") >= value(samples, "pamlab_loop_window_overruns") >= 0
    assert value(samples, "pamlab_runs", status="completed") == 0
    assert value(samples, "pamlab_runs", status="stopped") == 0
    assert value(samples, "pamlab_recorder_backlog", kind="samples") >= 0
    assert value(samples, "pamlab_audit_backlog") == 0

    async def with_panel_open() -> dict:
        ticket = admin.post("/api/ws-ticket").json()["ticket"]
        url = metrics_server.url.replace("http", "ws") + f"/ws/telemetry?ticket={ticket}&rate_hz=5"
        async with websockets.connect(url) as ws:
            await ws.recv()  # hello: the hub has the client
            return await asyncio.to_thread(scrape, prometheus)

    open_now = asyncio.run(with_panel_open())
    assert value(open_now, "pamlab_websocket_clients", socket="telemetry") == 1
    assert value(open_now, "pamlab_websocket_clients", socket="foxglove") == 0
    wait_for(lambda: value(scrape(prometheus), "pamlab_websocket_clients", socket="telemetry") == 0, 10)

    created = admin.post("/api/runs", json=RUN)
    assert created.status_code == 201, created.text
    run_id = created.json()["id"]
    wait_for(lambda: admin.get(f"/api/runs/{run_id}").json()["status"] == "completed", 60, period_s=0.2)
    admin.post("/api/estop").raise_for_status()
    after = scrape_until(prometheus, lambda s: value(s, "pamlab_state", state="ESTOP") == 1.0, 10)
    assert value(after, "pamlab_runs", status="completed") == 1
    assert value(after, "pamlab_runs", status="stopped") == 0
    assert value(after, "pamlab_trips_total", state="ESTOP", cause="estop") == 1
