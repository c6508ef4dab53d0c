"""Where tuning runs: a local Dask cluster of low-priority worker processes beside the service (default),
or an existing cluster named by PAMLAB_DASK_SCHEDULER=tcp://host:port.

The local cluster (scheduler, nannies, workers) lives in its own process, started niced, so every thread
of it runs at low priority from the start and none of them shares a GIL with the web process: a niced
thread inside the web process could hold the GIL while the kernel keeps it waiting for a core, and stall
the event loop's heartbeat to the control process. The cluster process ends when its parent does.

Environment:
- PAMLAB_DASK_SCHEDULER: address of an existing scheduler; its workers need pamlab installed.
- PAMLAB_DASK_WORKERS: worker processes of the local cluster (default: the machine's cores).
- PAMLAB_DASK_NICE: niceness added to each local worker (default 10).
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from distributed import WorkerPlugin

DEFAULT_NICE = 10

# The local cluster's housekeeping, slowed or off. Dask's defaults (event-loop health ticks every 20 ms, a
# statistical profiler sampling every worker's threads every 10 ms, the nanny's memory poll every 100 ms, a
# system monitor every 500 ms) feed a dashboard pamlab does not start. Measured here, with no job running,
# they cost 14 % of a core of the rig's PC beside the control loop (5.9 % scheduler and nannies, 4 % each
# worker), and as much taken from every job; with these, 1.9 %. A lab's own cluster keeps its own settings.
QUIET_DASK = {
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
}


@dataclass(frozen=True)
class ClusterConfig:
    scheduler: str | None = None
    workers: int = max(1, os.cpu_count() or 1)
    nice: int = DEFAULT_NICE

    @staticmethod
    def from_env() -> ClusterConfig:
        workers = os.environ.get("PAMLAB_DASK_WORKERS")
        return ClusterConfig(
            scheduler=os.environ.get("PAMLAB_DASK_SCHEDULER") or None,
            workers=int(workers) if workers else max(1, os.cpu_count() or 1),
            nice=int(os.environ.get("PAMLAB_DASK_NICE", DEFAULT_NICE)),
        )


def lower_priority(nice: int) -> None:
    """Raise the niceness of every thread of this process (Linux sets it per thread; threads started
    later inherit it from the thread that starts them)."""
    if nice > 0:
        try:
            tids = [int(t) for t in os.listdir("/proc/self/task")]
        except OSError:
            tids = [0]
        for tid in tids:
            try:
                current = os.getpriority(os.PRIO_PROCESS, tid)
                os.setpriority(os.PRIO_PROCESS, tid, min(19, max(current, nice)))
            except OSError:
                pass


class LowPriority(WorkerPlugin):
    """A Dask worker plugin: lower_priority at worker start, then a tiny batch to load the compiled kernels."""

    name = "pamlab-low-priority"

    def __init__(self, nice: int) -> None:
        self.nice = nice

    def setup(self, worker: Any) -> None:
        lower_priority(self.nice)
        warm_up()


def warm_up() -> None:
    """Load (or compile) the scored batch kernel with one 0.2-s run."""
    from pamcore.batch import score_runs
    from pamcore.controllers import make_controller
    from pamcore.plant import default_plant
    from pamcore.trajectory import steps

    c = make_controller("fuzzy")
    short = steps(initial_deg=10.0, steps_deg=[(0.1, 11.0)], duration_s=0.2, ramp_s=0.05)
    score_runs(c.kind, c.model_vector, c.gain_vector[None, :], [default_plant()], np.zeros(1, int), np.ones(1), short)


def connect(config: ClusterConfig) -> tuple[Any, Any]:
    """(client, local cluster process or None). Blocks while the cluster starts: call it from a thread."""
    from distributed import Client

    if config.scheduler:
        return Client(config.scheduler, timeout=30), None
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
    proc = subprocess.Popen(
        [sys.executable, "-m", "app.tuning.cluster", "--workers", str(config.workers), "--nice", str(config.nice)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=env,
        cwd=root,
    )
    assert proc.stdout is not None
    line = proc.stdout.readline().decode().strip()
    if not line.startswith("tcp://"):
        proc.kill()
        raise RuntimeError(f"the local tuning cluster did not start (exit {proc.wait()})")
    try:
        return Client(line, timeout=30), proc
    except Exception:
        proc.kill()
        raise


def serve_local(workers: int, nice: int) -> None:
    """The local cluster's process: niced first, then the cluster; prints the scheduler's address and runs
    until its parent exits or closes its stdin."""
    import dask
    from distributed import Client, LocalCluster

    if nice > 0:
        os.nice(nice)
    # A worker process is one core's worth of work. numba.set_num_threads is per thread, and Dask runs
    # tasks on its executor's threads, not the one a plugin's setup runs on: set at the workers' import
    # of numba instead, or each of them would spread its batch over every core, and two workers on two
    # cores would run four threads (and the 1-worker figure of the bench would already use both cores).
    os.environ["NUMBA_NUM_THREADS"] = "1"
    # The scheduler unpickles each task it is sent, so its first chunk would import pamcore (numba,
    # scipy.signal: more than a second here) while the job waits: import it before taking work.
    import app.tuning.work  # noqa: F401

    parent = os.getppid()
    dask.config.set(QUIET_DASK)  # nannies hand their config to the worker processes they start
    cluster = LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address=None,
        silence_logs=40,
    )
    client = Client(cluster)
    client.register_plugin(LowPriority(nice), name=LowPriority.name)
    print(cluster.scheduler_address, flush=True)
    closed = threading.Event()

    def watch_stdin() -> None:
        sys.stdin.read()
        closed.set()

    threading.Thread(target=watch_stdin, daemon=True).start()
    try:
        while not closed.wait(0.5) and os.getppid() == parent:
            pass
    finally:
        client.close()
        cluster.close()


def close(client: Any, cluster: Any) -> None:
    try:
        client.close()
    finally:
        if cluster is not None:
            try:
                cluster.stdin.close()
                cluster.wait(20)
            except (OSError, subprocess.TimeoutExpired):
                cluster.kill()
                cluster.wait(5)


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="pamlab's local tuning cluster (started by the service)")
    parser.add_argument("--workers", type=int, required=True)
    parser.add_argument("--nice", type=int, default=DEFAULT_NICE)
    args = parser.parse_args()
    serve_local(args.workers, args.nice)
