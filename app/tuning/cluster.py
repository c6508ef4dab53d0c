"""Where tuning runs: a local Dask cluster of low-priority worker processes beside the service (default),
or an existing cluster named by PAMLAB_DASK_SCHEDULER=tcp://host:port.

The local cluster (scheduler, nannies, workers) lives in its own process, started niced, so every thread
of it runs at low priority from the start and none of them shares a GIL with the web process: a niced
thread inside the web process could hold the GIL while the kernel keeps it waiting for a core, and stall
the event loop's heartbeat to the control process.

The cluster process dies with its parent, also while it is still starting: it watches its stdin (a pipe
whose only writer is the web process, so it reads end-of-file the moment the web process closes it or
dies, however it dies) from its first line, closes the cluster and, if that does not end it in
EXIT_GRACE_S, exits at once; Dask's worker processes exit when their nanny's process is gone. It runs
in its own session, so a Ctrl-C at the terminal reaches only the web process, which stops it in order.
It serves no HTTP (no dashboard, no /health or /info pages): only the scheduler's and workers' comms on
127.0.0.1, and those over mutual TLS with a key made for this cluster when it starts (Dask's
Security.temporary): a local user's process that connects to the scheduler's port without the key is
refused before it can submit a task (a task is pickled code, so an open scheduler would run anyone's code
as the service's user). The key lives in the cluster process and reaches the web process only through
the cluster process's stdout pipe, never a file or the environment.

Environment:
- PAMLAB_DASK_SCHEDULER: address of an existing scheduler; its workers need pamlab installed.
- PAMLAB_DASK_WORKERS: worker processes of the local cluster (default: the machine's cores).
- PAMLAB_DASK_NICE: niceness added to each local worker (default 10).
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import multiprocessing.util
import os
import select
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

DEFAULT_NICE = 10
EXIT_GRACE_S = 10.0  # the cluster process's own close after its parent went, before it exits regardless
STOP_WAIT_S = 12.0  # the web process's wait for that close, before it kills the cluster process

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


def launch(config: ClusterConfig) -> subprocess.Popen[bytes]:
    """Start the local cluster's process; it prints the scheduler's address when it is up (attach)."""
    root = str(Path(__file__).resolve().parents[2])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
    return subprocess.Popen(
        [sys.executable, "-m", "app.tuning.cluster", "--workers", str(config.workers), "--nice", str(config.nice)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        env=env,
        cwd=root,
        start_new_session=True,  # a Ctrl-C at the terminal is the service's to handle: it stops the cluster
    )


def attach(proc: subprocess.Popen[bytes]) -> Any:
    """A client of a launched cluster, once it is up. Blocks while it starts: call it from a thread; a
    stop (stop_process) from another thread ends the wait."""
    from distributed import Client

    assert proc.stdout is not None
    address = proc.stdout.readline().decode().strip()
    credentials = proc.stdout.readline().decode().strip()
    if not address.startswith("tls://") or not credentials:
        stop_process(proc)
        proc.stdout.close()
        raise RuntimeError(f"the local tuning cluster did not start (exit {proc.returncode})")
    try:
        return Client(address, timeout=30, security=client_security(json.loads(credentials)))
    except Exception:
        stop_process(proc)
        raise


def client_security(credentials: dict[str, str]) -> Any:
    """The client's side of the cluster's mutual TLS, from the PEM texts the cluster process printed."""
    from distributed.security import Security

    return Security(
        require_encryption=True,
        tls_ca_file=credentials["ca"],
        tls_client_cert=credentials["cert"],
        tls_client_key=credentials["key"],
    )


def connect(config: ClusterConfig) -> tuple[Any, Any]:
    """(client, local cluster process or None). Blocks while the cluster starts: call it from a thread."""
    from distributed import Client

    if config.scheduler:
        return Client(config.scheduler, timeout=30), None
    proc = launch(config)
    return attach(proc), proc


def stop_process(proc: subprocess.Popen[bytes], wait_s: float = STOP_WAIT_S) -> None:
    """End the cluster process: close its stdin (it closes the cluster and exits), and kill it if it has
    not gone in wait_s; its workers exit with it."""
    with contextlib.suppress(OSError):
        if proc.stdin is not None:
            proc.stdin.close()
    try:
        proc.wait(wait_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)


def _watch_parent(parent: int, up: threading.Event, gone: threading.Event) -> None:
    """Until stdin reads end-of-file (the web process closed it, or died) or the process is re-parented.
    Then a cluster that is up gets EXIT_GRACE_S to close; one still starting (which cannot be interrupted,
    and takes seconds, on a loaded machine minutes) is left at once."""
    fd = sys.stdin.fileno()
    while os.getppid() == parent:
        readable, _, _ = select.select([fd], [], [], 1.0)
        if readable and not os.read(fd, 4096):
            break
    gone.set()
    if up.is_set():
        time.sleep(EXIT_GRACE_S)
    _leave()


def _leave() -> None:
    """Exit now, from any thread. The worker processes are killed (multiprocessing's exit would join
    them), and the semaphores of their queues unlinked by multiprocessing's own finalizers (else its
    resource tracker unlinks them and warns of "leaked semaphore objects")."""
    for child in multiprocessing.active_children():
        child.kill()
    with contextlib.suppress(Exception):
        getattr(multiprocessing.util, "_run_finalizers")(0)  # noqa: B009 (untyped private function)
    os._exit(1)


def serve_local(workers: int, nice: int) -> None:
    """The local cluster's process: watching its parent first, niced, then the cluster; prints the
    scheduler's address and runs until its parent exits or closes its stdin."""
    up, gone = threading.Event(), threading.Event()
    threading.Thread(target=_watch_parent, args=(os.getppid(), up, gone), name="parent-watch", daemon=True).start()
    import dask
    from distributed import Client, Nanny, SpecCluster
    from distributed.security import Security

    from app.tuning.nodes import LowPriority, QuietScheduler, QuietWorker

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

    dask.config.set(QUIET_DASK)  # nannies hand their config to the worker processes they start
    host = "127.0.0.1"
    security = Security.temporary()  # one self-signed key for every role: whoever lacks it cannot connect
    comms = {"host": host, "protocol": "tls://", "security": security}
    # what LocalCluster(processes=True, threads_per_worker=1, dashboard_address=None, security=...) builds,
    # with the HTTP-less scheduler and workers
    worker = {
        "cls": Nanny,
        "options": {**comms, "nthreads": 1, "worker_class": QuietWorker, "silence_logs": 40, "dashboard": False},
    }
    cluster = SpecCluster(
        scheduler={"cls": QuietScheduler, "options": {**comms, "port": 0, "dashboard": False}},
        workers=dict.fromkeys(range(workers), worker),
        worker=worker,
        silence_logs=40,
        security=security,
    )
    client = Client(cluster, security=security)
    try:
        client.register_plugin(LowPriority(nice), name=LowPriority.name)
        up.set()
        print(cluster.scheduler_address, flush=True)
        credentials = {
            "ca": security.tls_ca_file,
            "cert": security.tls_client_cert,
            "key": security.tls_client_key,
        }
        print(json.dumps(credentials), flush=True)
        gone.wait()
    except BrokenPipeError:
        pass  # the web process went while the cluster started
    finally:
        client.close()
        cluster.close(timeout=EXIT_GRACE_S)


def close(client: Any, cluster: Any) -> None:
    try:
        client.close(timeout=5)
    finally:
        if cluster is not None:
            stop_process(cluster)
            cluster.stdout.close()


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="pamlab's local tuning cluster (started by the service)")
    parser.add_argument("--workers", type=int, required=True)
    parser.add_argument("--nice", type=int, default=DEFAULT_NICE)
    args = parser.parse_args()
    serve_local(args.workers, args.nice)
