"""The control process: a fixed-rate loop around ControlLoop, started with multiprocessing's spawn.

Timing: the loop sleeps to each deadline (with the kernel's timer slack cut to 1 us where allowed) on its
e-stop lane, so an e-stop wakes it at once and is taken in a tick that starts then (the ticks keep their
rate from there; in a latched state, whose output is safe already, it waits for the deadline), and
measures every tick: period error (start minus deadline), execution time, overruns. If it falls a whole
period behind it does not try to catch up; it skips to the next deadline and counts an overrun.

Safety: the rig's driver is opened once, and its first command is the safe output; the warm-up runs on
a private simulator that touches no rig. SIGTERM and SIGINT end the loop at the next tick, and whatever
ends the process — a signal, an exception outside a tick, the web process gone — its last act is the
driver's safe output.
"""

from __future__ import annotations

import ctypes
import gc
import importlib
import logging
import math
import os
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from multiprocessing.queues import Queue
from types import FrameType
from typing import Any, NoReturn

from app.control.drivers import DriverConfig, check_rate, driver_capabilities, make_driver
from app.control.drivers.sim import SimulatorDriver
from app.control.proc.loop import ControlLoop
from app.control.shared import commands as c
from app.control.shared.estop_lane import EStopLane
from app.control.shared.ring import Heartbeat, TelemetryRing
from app.control.shared.safety import LATCHED, Limits, State, Trip
from app.logs import log_to_stderr

PR_SET_TIMERSLACK = 29
MAX_COMMANDS_PER_TICK = 16
GC_PERIOD_S = 1.0
log = logging.getLogger("pamlab.control.process")


@dataclass(frozen=True)
class LoopConfig:
    rate_hz: float = 1000.0
    driver: str = "sim"
    seed: int = 0
    rest_angle_deg: float = 10.0
    plant: str = "paper-sim"
    # after the web process is gone: hold this long, then exit, leaving the ring for the next start's recovery
    orphan_grace_s: float = 15.0
    realtime: bool = True  # ask for SCHED_FIFO where the process may have it; falls back quietly
    limits: Limits = field(default_factory=Limits)
    driver_options: dict[str, Any] = field(default_factory=dict)
    driver_modules: tuple[str, ...] = ()  # modules that register more drivers (a lab's own hardware)


@dataclass(frozen=True)
class Generation:
    """Where a (re)started control process picks up: ticks and sequence numbers keep rising across
    restarts, and a restart after a crash begins latched in HOLD."""

    first_tick: int = 0
    first_seq: int = 0
    initial: Trip | None = None


def _tune_scheduling(realtime: bool) -> dict[str, Any]:
    notes: dict[str, Any] = {}
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        notes["timer_slack_ns"] = 1000 if libc.prctl(PR_SET_TIMERSLACK, 1000, 0, 0, 0) == 0 else None
    except OSError:
        notes["timer_slack_ns"] = None
    if realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            notes["scheduler"] = "SCHED_FIFO 50"
        except (PermissionError, OSError) as exc:
            notes["scheduler"] = f"default ({exc})"
    return notes


def warm_up(period: float, config: LoopConfig) -> None:
    """Exercise every path of a tick on a private simulator and a throwaway loop: the first call of a
    compiled kernel or a lazily imported module costs milliseconds, which must not land in a real tick.
    Nothing here touches the rig's driver."""
    from pamcore.controllers import CONTROLLERS
    from pamcore.trajectory import lift_hold_return

    rest = math.radians(config.rest_angle_deg)
    rig = SimulatorDriver(dt=period, rest_angle_rad=rest, seed=1)
    quiet = logging.getLogger("pamlab.control")
    level = quiet.level
    quiet.setLevel(logging.CRITICAL)  # its state changes are rehearsals, not the rig's
    loop = ControlLoop(rig, period, lambda _message: None, config.limits)
    script: list[c.Command] = [
        c.StartRun(0, lift_hold_return(rest_deg=config.rest_angle_deg), "ff+fuzzy", {}, 10.0, "warm-up")
    ]
    script += [c.SetController(name, {}, "warm-up") for name in CONTROLLERS]
    script += [
        c.SetGains({"k_m": 0.6}, "warm-up"),
        c.SimPayload(11.0, 0.5, "warm-up"),
        c.Hold("warm-up"),
        c.Reset("warm-up"),
        c.StartRun(0, lift_hold_return(rest_deg=config.rest_angle_deg), "ff+pid", {}, 10.0, "warm-up"),
        c.StopRun("warm-up"),
        c.Lower(rest, math.radians(5.0), "warm-up"),
        c.EStop("warm-up"),
        c.Reset("warm-up"),
        c.Move(rest + math.radians(5.0), math.radians(5.0), "warm-up"),
        c.EStop("warm-up"),
        c.Reset("warm-up"),
    ]
    beat = 0

    def tick(commands: list[c.Envelope]) -> None:
        nonlocal beat
        beat += 1
        loop.tick(
            t=0.0, wall=0.0, heartbeat=float(beat), period_error=0.0, exec_time=0.0, overran=False, commands=commands
        )

    # each controller through a whole (short) lift-hold-return: the return takes other branches than the lift
    # (extension instead of contraction, venting instead of filling), compiled on their first call
    short = lift_hold_return(
        rest_deg=config.rest_angle_deg, rest_s=0.03, lift_s=0.1, hold_s=0.03, return_s=0.1, final_rest_s=0.03
    )
    for k, name in enumerate(CONTROLLERS):
        tick([c.Envelope(k, c.StartRun(0, short, name, {}, 23.0, "warm-up"))])
        for _ in range(round(short.duration_s / period) + 5):
            tick([])
    for k, command in enumerate(script):
        tick([c.Envelope(k, command)])
        for _ in range(19):
            tick([])
    quiet.setLevel(level)


class _Signals:
    """SIGTERM / SIGINT: finish this tick, then leave through the safe exit."""

    def __init__(self) -> None:
        self.received: str | None = None
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, self._on_signal)

    def _on_signal(self, signum: int, _frame: FrameType | None) -> None:
        self.received = signal.Signals(signum).name


def _drain(lane: Queue, limit: int) -> list[c.Envelope]:
    out: list[c.Envelope] = []
    for _ in range(limit):
        try:
            out.append(lane.get_nowait())
        except queue.Empty:
            break
    return out


def _sleep_until(deadline: float, estops: EStopLane, latched: bool) -> float:
    """Sleep to the next tick's deadline, or less: an e-stop in the lane ends the sleep, and the next tick
    starts at once, the schedule continuing from it (returns the deadline to tick at). Latched (HOLD, ESTOP,
    FAULT: the output is safe already) the sleep is not cut, so a flood of e-stops cannot speed the loop."""
    delay = deadline - time.monotonic()
    if delay <= 0.0:
        return deadline
    if latched:
        time.sleep(delay)
        return deadline
    if estops.wait(delay):
        return min(deadline, time.monotonic())
    return deadline


def _flush(out: Queue, timeout_s: float = 2.0) -> None:
    """Let the last messages (the run's end, the reason for leaving) reach the web process, but never
    wait on a reader that has stopped reading."""
    out.close()
    flusher = threading.Thread(target=out.join_thread, daemon=True)
    flusher.start()
    flusher.join(timeout_s)
    out.cancel_join_thread()


def _refuse_start(
    reason: str, out: Queue, ring: TelemetryRing, heartbeat: Heartbeat, generation: Generation
) -> NoReturn:
    """The start failed before the loop began (the web process reports the reason and exits): go."""
    out.put_nowait(
        c.Event(c.EventKind.START_FAILED, generation.first_tick, time.time(), "control", None, {"reason": reason})
    )
    _flush(out)
    ring.close(unlink=True)
    heartbeat.close(unlink=True)
    sys.exit(3)


def run(
    config: LoopConfig,
    commands: Queue,
    estops: EStopLane,
    out: Queue,
    ring_name: str,
    heartbeat_name: str,
    parent_pid: int,
    generation: Generation = Generation(),
) -> None:
    """Entry point of the spawned process."""
    log_to_stderr("control")
    # its own process group: a Ctrl-C meant for the web process reaches it only as the web's Shutdown
    os.setpgid(0, 0)
    signals = _Signals()
    ring = TelemetryRing(ring_name)
    heartbeat = Heartbeat(heartbeat_name)
    period = 1.0 / config.rate_hz
    for module in config.driver_modules:
        importlib.import_module(module)
    try:
        # a rate the driver cannot serve is refused before the warm-up and before the rig is opened
        check_rate(config.driver, config.rate_hz, driver_capabilities(config.driver))
    except ValueError as exc:
        _refuse_start(str(exc), out, ring, heartbeat, generation)
    warm_up(period, config)
    # A full collection walks every object numpy, scipy and numba brought in: a hundred milliseconds and
    # more, at a moment of the allocator's choosing. Collect now, before the rig is opened (a device
    # watchdog counts from its first exchange), freeze what is left, and from here on collect only the
    # young generation, between ticks, on a schedule.
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        driver = make_driver(
            config.driver,
            DriverConfig(
                dt=period,
                rest_angle_rad=math.radians(config.rest_angle_deg),
                seed=config.seed,
                plant=config.plant,
                options=config.driver_options,
            ),
        )
    except Exception as exc:  # the rig is held by another, unreachable, misconfigured: say which, and go
        _refuse_start(f"driver {config.driver!r} could not be opened: {exc}", out, ring, heartbeat, generation)
    driver.write_safe()
    initial = generation.initial
    if initial is None and not driver.capabilities.simulated:
        # a fresh service cannot know what happened to a real arm while no loop drove it
        initial = Trip(State.HOLD, "the service started on a rig: check the arm, then reset")
    # only now: the warm-up's compiling and loading at real-time priority would hold a core for seconds
    # against every other real-time loop on the machine
    notes = _tune_scheduling(config.realtime)
    loop = ControlLoop(
        driver,
        period,
        out.put_nowait,
        config.limits,
        first_tick=generation.first_tick,
        first_seq=generation.first_seq,
        initial=initial,
    )
    normal_exit = "shut down by the web process"
    exit_reason = normal_exit
    orphaned_at: float | None = None
    try:
        next_gc = time.monotonic() + GC_PERIOD_S
        loop.emit(
            c.Event(
                c.EventKind.READY,
                loop.tick_count,
                time.time(),
                "control",
                None,
                {
                    "pid": os.getpid(),
                    **notes,
                    "driver": driver.info(),
                    "controller": loop.controller.name,
                    "gains": loop.controller.describe_gains(),
                    "state": loop.supervisor.state.name,
                    "first_tick": generation.first_tick,
                },
            )
        )
        start = time.monotonic()
        deadline = start
        exec_time = 0.0
        while not loop.shutdown:
            if signals.received:
                exit_reason = f"control process ended by {signals.received}"
                break
            now = time.monotonic()
            period_error = now - deadline
            overran = period_error > period
            if overran:
                deadline = now  # fell a period behind: start again from here, do not burst
            # e-stops have their own lane and go first: nothing queued ahead of them delays one
            pending = estops.read(MAX_COMMANDS_PER_TICK) + _drain(commands, MAX_COMMANDS_PER_TICK)
            begin = time.monotonic()
            # the parent's death shows at once (re-parenting); the heartbeat catches a web process that hangs
            web_alive = os.getppid() == parent_pid
            row = loop.tick(
                t=now - start,
                wall=time.time(),
                heartbeat=heartbeat.last(),
                period_error=period_error,
                exec_time=exec_time,
                overran=overran,
                commands=pending,
                web_alive=web_alive,
            )
            ring.write(row)
            exec_time = time.monotonic() - begin
            if not web_alive:
                orphaned_at = orphaned_at or now
                if now - orphaned_at > config.orphan_grace_s and loop.supervisor.state != State.RUNNING:
                    exit_reason = "the web process is gone"
                    break
            deadline += period
            if now >= next_gc:
                gc.collect(0)
                next_gc = now + GC_PERIOD_S
            deadline = _sleep_until(deadline, estops, loop.supervisor.state in LATCHED)
    except BaseException as exc:
        exit_reason = f"control process failed outside a tick: {type(exc).__name__}: {exc}"
        raise
    finally:
        loop.close(exit_reason, time.time(), fault=exit_reason != normal_exit)
        try:
            driver.close()
        finally:
            out.put_nowait(
                c.Event(c.EventKind.EXITED, loop.tick_count, time.time(), "control", None, {"reason": exit_reason})
            )
            _flush(out)
            # an orphan leaves its ring for the next start of the service, which stores the samples and
            # state changes its web process never received, and then removes it (app/services/takeover.py)
            ring.close(unlink=orphaned_at is None)
            heartbeat.close(unlink=True)
            sys.stdout.flush()
