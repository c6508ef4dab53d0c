"""The same job on a Dask cluster of two worker processes over TLS gives the local run's numbers exactly; a
client without the cluster's key cannot connect."""

from __future__ import annotations

import os

import numpy as np
import pytest

from app.schemas.tuning import TuningSpec
from app.tuning import jobs
from app.tuning.cluster import QUIET_DASK, ClusterConfig, close, connect
from app.tuning.evaluation import NullSink
from app.tuning.spec import plan
from app.tuning.work import DaskExecutor, LocalExecutor
from tests.app.tuning.conftest import SHORT


def task_threads(_: int) -> tuple[int, int]:
    import numba

    return numba.get_num_threads(), numba.config.NUMBA_NUM_THREADS


@pytest.fixture(scope="module")
def client():
    c, cluster = connect(ClusterConfig(workers=2, nice=5))
    yield c
    close(c, cluster)


def worker_config() -> dict[str, object]:
    import dask

    return {key: dask.config.get(key) for key in QUIET_DASK}


def scheduler_config(dask_scheduler: object) -> dict[str, object]:
    return worker_config()


def test_the_local_cluster_runs_its_housekeeping_quietly(client):
    # the profiler, the 20-ms loop ticks and the 100-ms memory polls are off or slowed in the scheduler
    # and in every worker (the nanny hands the cluster process's config to the worker it starts)
    assert client.run_on_scheduler(scheduler_config) == QUIET_DASK
    seen = client.run(worker_config)
    assert len(seen) == 2 and all(config == QUIET_DASK for config in seen.values())


def test_a_client_without_the_clusters_key_is_refused(client):
    from distributed import Client
    from distributed.security import Security

    address = client.scheduler.address
    assert address.startswith("tls://127.0.0.1:")
    with pytest.raises(OSError):  # plain TCP: the TLS handshake never completes
        Client(address.replace("tls://", "tcp://"), timeout=5)
    with pytest.raises(OSError):  # TLS with a key of its own: the scheduler does not know its certificate
        Client(address, timeout=5, security=Security.temporary())


def test_two_workers_over_tls_give_the_local_results_exactly(client):
    workers = client.scheduler_info()["workers"]
    assert len(workers) == 2 and all(addr.startswith("tls://") for addr in workers)
    # the workers run at lower priority, with one numba thread each where their tasks run (numba's count
    # is per thread: a task runs on the worker's executor thread, not on the one client.run uses)
    seen = client.run(lambda: os.getpriority(os.PRIO_PROCESS, 0))
    assert all(nice >= 5 for nice in seen.values())
    probes = [client.submit(task_threads, i, pure=False) for i in range(8)]
    assert set(client.gather(probes)) == {(1, 1)}
    spec = TuningSpec.model_validate(
        {
            "kind": "robust",
            "controller": "ff+pid",
            "gains": [
                {"name": "k_p", "low": 2.0, "high": 6.0, "points": 3},
                {"name": "k_i", "low": 1.0, "high": 3.0, "points": 2},
            ],
            "payloads_kg": [11.0, 34.0],
            "draws": 2,
            "trajectory": SHORT,
        }
    )
    checked = plan(spec)
    local, remote = NullSink(), NullSink()
    a = jobs.run(checked, LocalExecutor(), local)
    executor = DaskExecutor(client)
    assert executor.workers == 2
    b = jobs.run(checked, executor, remote)
    assert len(a["candidates"]) == 6
    for key in ("mean_j", "worst_j", "mean_nu", "mean_omega", "worst_rms_error_deg"):
        assert np.array_equal([c[key] for c in a["candidates"]], [c[key] for c in b["candidates"]]), key
    assert a["best_mean"] == b["best_mean"]
