"""The control process as a process: a signal ends it through the safe exit, a queue that fills answers
at once, an e-stop overtakes what is queued, and an e-stop wakes the loop instead of waiting for its tick."""

from __future__ import annotations

import os
import signal
import threading
import time
from pathlib import Path

import pytest

from app.control.proc.process import LoopConfig
from app.control.shared import commands as c
from app.control.shared.ring import INDEX, TelemetryRing
from app.control.shared.safety import Limits, State
from app.control.web.client import COMMAND_QUEUE, ControlClient, ControlUnavailable
from pamcore.trajectory import lift_hold_return
from tests.support.wait import wait_for

pytestmark = pytest.mark.timing


class Inbox:
    def __init__(self) -> None:
        self.messages: list[c.Ack | c.Event] = []
        self.lock = threading.Lock()

    def __call__(self, message: c.Ack | c.Event) -> None:
        with self.lock:
            self.messages.append(message)

    def events(self, kind: str) -> list[c.Event]:
        with self.lock:
            return [m for m in self.messages if isinstance(m, c.Event) and m.kind == kind]

    def wait(self, kind: str, timeout_s: float) -> list[c.Event]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = self.events(kind)
            if found:
                return found
            time.sleep(0.02)
        raise AssertionError(f"no {kind} event within {timeout_s} s")


@pytest.fixture(params=[1000.0])
def control(tmp_path: Path, request: pytest.FixtureRequest):  # type: ignore[no-untyped-def]
    rate_hz = request.param
    config = LoopConfig(
        rate_hz=rate_hz,
        driver="recording" if rate_hz >= 500.0 else "recording-fine",
        driver_modules=("tests.app.control.recording_driver",),
        driver_options={"record_path": str(tmp_path / "valve.log")},
        realtime=False,
        limits=Limits(tick_s=1.0 / rate_hz),
    )
    client = ControlClient(config)
    inbox = Inbox()
    client.add_listener(inbox)
    beating = threading.Event()

    def beat() -> None:  # the web process's event loop does this in the service
        while not beating.is_set():
            client.beat()
            time.sleep(0.02)

    beater = threading.Thread(target=beat, daemon=True)
    beater.start()
    client.start()
    yield client, inbox, tmp_path / "valve.log"
    beating.set()
    client.stop()


def test_sigterm_ends_the_run_records_why_and_leaves_the_valve_at_its_safe_output(control):
    client, inbox, valve_log = control
    trajectory = lift_hold_return(rest_s=0.5, lift_s=5.0)
    assert client.send(c.StartRun(11, trajectory, "ff+pid", {}, 23.0, "op")).ok
    time.sleep(2.0)  # the valve is working
    pid = client.ready_info["pid"]
    os.kill(pid, signal.SIGTERM)
    exited = inbox.wait("exited", 10.0)
    assert "SIGTERM" in exited[0].data["reason"]
    ended = inbox.events("run_ended")
    assert ended[0].run_id == 11 and ended[0].data["status"] == "aborted" and "SIGTERM" in ended[0].data["reason"]
    fault = [e for e in inbox.events("state") if e.data["new"] == "FAULT"]
    assert fault and "SIGTERM" in fault[0].data["reason"]
    lines = valve_log.read_text().splitlines()
    assert lines[-1] == "close last=0.0" and "safe 0.0" in lines[:-1]  # the last act: the safe output
    # and the web process's side starts a fresh one, latched in HOLD
    restarted = inbox.wait("control_restarted", 30.0)
    assert restarted[0].data["state"] == "HOLD"
    assert client.alive and client.ready_info["pid"] != pid and client.ready_info["state"] == "HOLD"


def test_a_full_queue_answers_at_once_and_an_estop_overtakes_it(control):
    client, _inbox, _ = control
    pid = client.ready_info["pid"]
    os.kill(pid, signal.SIGSTOP)  # a control process that takes nothing from its queue for a while
    # stopped only once its loop's thread is: on a loaded VM it ran one more tick after kill() returned and
    # took the first command in it (CI: the e-stop at tick 11, a command at 10)
    wait_for(lambda: _main_thread_stopped(pid), 5.0, 0.001)
    try:
        futures = [client.submit(c.SetGains({"k_m": 0.5}, "op"))[1] for _ in range(COMMAND_QUEUE)]
        started = time.monotonic()
        with pytest.raises(ControlUnavailable, match="queue is full"):
            client.submit(c.SetGains({"k_m": 0.5}, "op"))
        assert time.monotonic() - started < 0.5  # at once, not after a time-out
        _, estop = client.submit(c.EStop("viewer"))  # its own lane is not full; in it as submit returns
        assert not client._current.estops.empty()
    finally:
        os.kill(pid, signal.SIGCONT)
    estop_ack = estop.result(10.0)
    acks = [f.result(10.0) for f in futures]
    assert estop_ack.ok
    assert estop_ack.tick <= min(a.tick for a in acks)  # taken in the first tick after the stall, first


def _main_thread_stopped(pid: int) -> bool:
    """/proc's state of the process's main thread (the loop's) is T: stopped by a signal."""
    stat = Path(f"/proc/{pid}/stat").read_text()
    return stat[stat.rindex(")") + 2] == "T"


def _estop_tick_wall(ring: TelemetryRing, seconds: float) -> float:
    """The wall time the loop stamped on its first tick in ESTOP (the row follows the tick's ack)."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        rows = ring.read_new().rows
        hit = rows[rows[:, INDEX["state"]] == State.ESTOP]
        if hit.size:
            return float(hit[0, INDEX["wall"]])
        time.sleep(0.005)
    raise AssertionError(f"no ESTOP tick within {seconds} s")


@pytest.mark.parametrize("control", [10.0], indirect=True)
def test_an_estop_wakes_the_loop_at_once_instead_of_waiting_for_its_next_tick(control):
    # at 10 Hz a tick is due every 100 ms: before, an e-stop waited for it (50 ms on average, 100 at most)
    client, _inbox, _ = control
    ring = TelemetryRing(client.ring.name)
    latencies = []
    try:
        for _ in range(8):
            client.send(c.Reset("op"), timeout_s=5.0)  # out of the last one's ESTOP (refused in IDLE: the first)
            time.sleep(0.05)  # inside a period: the loop is asleep
            ring.read_new()
            sent = time.time()
            assert client.send(c.EStop("viewer"), timeout_s=5.0).ok
            latencies.append(_estop_tick_wall(ring, 5.0) - sent)
    finally:
        ring.close()
    assert max(latencies) < 0.04, latencies  # before: 8 in a row under 40 ms, one chance in 1500
