"""Start-up and shut-down of a real `pamlab serve`: a failed start exits non-zero within seconds and leaves
no child (control process, tuning cluster and its workers); Ctrl-C at the terminal stops the tuning
cluster with the service; neither leaves multiprocessing's "leaked semaphore objects" warning."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from tests.app.conftest import ADMIN_PASSWORD, free_port
from tests.app.procs import MARK, kill_marked, marked, wait_gone

FAILED = "pamlab: cannot start the control process"


class Service:
    def __init__(self, tmp_path: Path, env: dict[str, str]) -> None:
        self.mark = uuid.uuid4().hex[:12]
        self.log = tmp_path / "serve.log"
        port = free_port()
        self.url = f"http://127.0.0.1:{port}"
        database_url = f"sqlite:///{tmp_path / 'pamlab.db'}"
        self.process = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(port), "--database-url", database_url],
            stdout=self.log.open("wb"),
            stderr=subprocess.STDOUT,
            env={
                **os.environ,
                MARK: self.mark,
                "PAMLAB_ADMIN_PASSWORD": ADMIN_PASSWORD,
                "PAMLAB_VISER_PORT": "0",
                **env,
            },
            start_new_session=True,  # its own process group, as at a terminal: killpg is the terminal's Ctrl-C
        )

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_for(self, needle: str, seconds: float) -> float:
        """The monotonic time at which the log first holds `needle`."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if needle in self.text():
                return time.monotonic()
            if self.process.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no {needle!r} in the log: {self.text()[-3000:]}")

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()
        kill_marked(self.mark)


@pytest.fixture
def start(tmp_path: Path) -> Iterator[Callable[..., Service]]:
    started: list[Service] = []

    def _start(**env: str) -> Service:
        service = Service(tmp_path, env)
        started.append(service)
        return service

    yield _start
    for service in started:
        service.stop()


def _leaves_at_once(service: Service) -> None:
    failed_at = service.wait_for(FAILED, 240.0)
    code = service.process.wait(60)
    took = time.monotonic() - failed_at
    left = wait_gone(service.mark, 1.0)
    assert code != 0
    # before: 10 s (the tuning cluster's thread was waited for) and the cluster left running; at the start
    # limit, for as long as the control process's warm-up took (multiprocessing's exit handler joined it)
    assert took < 5.0, service.text()[-3000:]
    assert left == {}, left
    assert "leaked" not in service.text()


def test_a_start_past_the_start_limit_exits_at_once_and_leaves_no_child(start):
    # the control process cannot be ready in 10 ms: it is still in its warm-up, which ignores SIGTERM
    service = start(PAMLAB_START_TIMEOUT_S="0.01")
    _leaves_at_once(service)
    text = service.text()
    # its own segments only: the tests beside it in other xdist workers make and (killed) leave theirs
    named = re.search(r"its shared memory: (/dev/shm/pamlab-\w+-ring) and (/dev/shm/pamlab-\w+-hb)", text)
    assert named is not None, text[-3000:]
    segments = [Path(name) for name in named.groups()]
    # the killed control process's ring and heartbeat are unlinked for it
    assert [segment for segment in segments if segment.exists()] == []
    # the start-up said what it was waiting for, and for how long
    assert "pamlab: loading the compiled kernels" in text
    assert "pamlab: starting the control process: its warm-up, then the driver (up to 0.01 s)" in text
    assert f"{FAILED}: the control process did not start" in text


def test_a_driver_that_cannot_be_opened_exits_at_once_and_leaves_no_child(start):
    # a Modbus rig where nothing listens: the control process starts, cannot open it, and the service goes
    service = start(PAMLAB_DRIVER="modbus", PAMLAB_MODBUS_HOST="127.0.0.1", PAMLAB_MODBUS_PORT=str(free_port()))
    _leaves_at_once(service)


def test_an_unknown_driver_is_refused_before_anything_starts(start):
    # the driver's capabilities give the loop's rate, so the command line already knows it has none (exit 2)
    service = start(PAMLAB_DRIVER="no-such-driver")
    assert service.process.wait(60) == 2
    assert "unknown driver 'no-such-driver'" in service.text()
    assert wait_gone(service.mark, 1.0) == {}


def test_a_start_limit_that_is_not_a_positive_time_is_refused(start):
    for bad in ("0", "-5", "nan", "inf"):
        service = start(PAMLAB_START_TIMEOUT_S=bad)
        assert service.process.wait(60) == 2, bad
        assert "start_timeout_s" in service.text(), service.text()
        assert wait_gone(service.mark, 1.0) == {}


def _cluster_process(mark: str, seconds: float) -> int:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        for pid, command in marked(mark).items():
            if "app.tuning.cluster" in command:
                return pid
        time.sleep(0.01)
    raise AssertionError(f"no tuning cluster process within {seconds} s")


def test_ctrl_c_stops_the_tuning_cluster_with_the_service(start):
    service = start()
    # caught at its start (its Dask import alone takes seconds) and kept from going on: a cluster that
    # is still starting, as on a loaded machine for a minute and more, and answers nothing meanwhile
    cluster = _cluster_process(service.mark, 60.0)
    os.kill(cluster, signal.SIGSTOP)
    service.wait_for("pamlab: serving on", 240.0)
    os.killpg(service.process.pid, signal.SIGINT)  # the terminal's Ctrl-C: to every process of the group
    # before: the service left it as it was (its stop waited 10 s for the start-up thread, then closed
    # nothing), and a cluster that went on starting lived on with its two workers for about 35 s
    assert service.process.wait(30) == 0
    left = wait_gone(service.mark, 1.0)
    assert left == {}, left
    assert "leaked" not in service.text()


def test_a_failed_start_after_an_unclean_end_leaves_the_next_start_latched(start, tmp_path: Path):
    from app.db.engine import make_engine, migrate, session_factory
    from app.services import takeover

    url = f"sqlite:///{tmp_path / 'pamlab.db'}"
    migrate(url)
    engine = make_engine(url)
    sessions = session_factory(engine)
    try:
        takeover.begin(sessions)  # a start that then ended without shutting down (kill -9)
        service = start(PAMLAB_START_TIMEOUT_S="0.01")
        _leaves_at_once(service)
        # the failed start did not note a clean stop: the next start still holds the arm
        assert takeover.begin(sessions).latched_reason is not None
    finally:
        engine.dispose()
