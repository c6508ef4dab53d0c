"""A fit's starts spread over the tuning cluster's workers (app/services/model_fit.py fit_on_cluster): the
best kept, and the same answer as the starts solved in turn (fit)."""

from __future__ import annotations

import numpy as np

from app.services.model_fit import fit, fit_on_cluster, job_arrays
from pamcore.identify import RecordedRun, plant_for
from pamcore.plant import default_plant
from pamcore.trajectory import PayloadSchedule
from tests.app.services.twin_support import simulated


def _job(starts: int) -> dict:
    hidden = plant_for(default_plant(), {"viscous_damping_nms": 22.0 * 1.3, "muscle_force_scale": 0.95 * 0.8})
    runs = []
    for seed, (controller, payload_kg) in enumerate((("ff+pid", 10.0), ("pid", 40.0))):
        r = simulated(hidden, controller, PayloadSchedule(payload_kg), seed=seed)
        runs.append(RecordedRun(r.t, r.u, r.theta_measured, r.pressure_measured, r.payload_kg, name=controller))
    return {
        "runs": [job_arrays(runs[0])],
        "holdout": [job_arrays(runs[1])],
        "base": "paper-sim",
        "parameters": ["viscous_damping_nms", "muscle_force_scale"],
        "bounds": {},
        "starts": starts,
        "seed": 3,
    }


def test_the_starts_spread_over_the_workers_and_give_the_local_answer():
    from distributed import Client, LocalCluster

    job = _job(starts=3)
    here = fit(job)
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None)
    with cluster, Client(cluster) as client:
        there = fit_on_cluster(client, job, 300.0)
        workers = sorted(client.scheduler_info()["workers"])
    assert there.pop("start_workers") == workers  # 3 starts on 2 workers: both took some
    here.pop("elapsed_s"), there.pop("elapsed_s")
    assert there == here  # bit for bit: the same starts, the same best, the same finish
    assert here["starts"] == 3 and here["identifiable"] == {"viscous_damping_nms": True, "muscle_force_scale": True}
    assert np.isclose(here["parameters"]["muscle_force_scale"], 0.76, rtol=0.02)
