"""The local tuning cluster's process: it serves no HTTP, it dies with its parent (also while it is still
starting), and a service stopped while its cluster starts stops the cluster with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator

import httpx
import pytest

from app.services.tuning import TuningService
from app.tuning.cluster import EXIT_GRACE_S, ClusterConfig, close, connect
from tests.app.procs import MARK, kill_marked, listening_ports, marked, wait_gone


@pytest.fixture
def mark(monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    """A marker in the environment of every process the test starts (inherited by their children)."""
    value = uuid.uuid4().hex[:12]
    monkeypatch.setenv(MARK, value)
    yield value
    kill_marked(value)


def _answers_http(port: int) -> bool:
    try:
        httpx.get(f"http://127.0.0.1:{port}/health", timeout=2.0)
    except httpx.HTTPError:  # a Dask comm reads the request as a frame header and never answers it
        return False
    return True


def test_the_local_cluster_serves_no_http(mark: str):
    client, cluster = connect(ClusterConfig(workers=2, nice=5))
    try:
        processes = list(marked(mark))
        assert len(processes) >= 3, processes  # the cluster's process and its two workers (and Dask's tracker)
        ports = listening_ports(processes)
        # Dask's comms: the scheduler's, and each worker's and its nanny's; before, also an HTTP server in
        # the scheduler (8787: /health, /info/main/workers.html, /metrics) and in each worker, though the
        # dashboard was off
        assert len(ports) == 5, ports
        assert [port for port in ports if _answers_http(port)] == []
        assert client.scheduler_info()["services"] == {}
        assert client.submit(sum, [1, 2, 3]).result(timeout=30) == 6  # the cluster still works
    finally:
        close(client, cluster)
    assert wait_gone(mark, 5.0) == {}


PARENT = """
import sys, time
from app.tuning.cluster import ClusterConfig, connect, launch
if sys.argv[1] != "up":
    proc = launch(ClusterConfig(workers=2, nice=5))
else:
    _client, proc = connect(ClusterConfig(workers=2, nice=5))
print(proc.pid, flush=True)
time.sleep(600)
"""


@pytest.mark.parametrize("when", ["starting", "workers starting", "up"])
def test_the_cluster_process_dies_with_its_parent(mark: str, when: str):
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, when], stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True
    )
    assert parent.stdout is not None and parent.stderr is not None
    cluster_pid = int(parent.stdout.readline())
    assert cluster_pid in marked(mark)
    if when == "workers starting":
        # the parent, the cluster's process, its resource tracker and a worker: the nannies' queues exist
        deadline = time.monotonic() + 60.0
        while len(marked(mark)) < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
    os.kill(parent.pid, signal.SIGKILL)  # as a failed or killed service: no chance to stop anything
    parent.wait()
    parent.stdout.close()
    # before, it lived on with parent 1 until its start-up ended and its address could not be printed,
    # 33-37 s here, 20-38 min on a loaded machine; while starting it now leaves at once, and a cluster that
    # is up closes within its grace
    left = wait_gone(mark, (2.0 if when != "up" else EXIT_GRACE_S) + 3.0)
    assert left == {}, left
    # the cluster's stderr (and its resource tracker's) is the parent's: read to its end, now that all of
    # them are gone; a cluster process that just exited would leave its workers' queues' semaphores to the
    # tracker, which warns of them ("There appear to be 12 leaked semaphore objects")
    errors = parent.stderr.read().decode(errors="replace")
    parent.stderr.close()
    assert "leaked" not in errors, errors


def test_a_service_stopped_while_its_cluster_starts_stops_the_cluster(mark: str, sessions):
    service = TuningService(sessions, "sqlite://", broadcast=lambda message: None, config=ClusterConfig(workers=2))
    service.start()
    deadline = time.monotonic() + 10.0
    while not marked(mark) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert marked(mark), "the cluster process was not launched"
    began = time.monotonic()
    service.stop()  # the cluster takes seconds to start (it imports Dask and pamcore): it is starting now
    took = time.monotonic() - began
    # before: the stop waited 10 s for the thread waiting on the cluster, and left the cluster running
    assert took < 5.0
    assert marked(mark) == {}
    assert service.health()["ready"] is False
