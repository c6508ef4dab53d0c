"""Tuning jobs in the service: queued in the database, run one at a time by a job thread on the Dask
cluster, progress kept in memory for REST and pushed to the WebSocket hub.

Nothing here runs a simulation in the web process: the job thread only cuts chunks, waits for the
cluster's results and writes them down. The local cluster runs in its own niced process
(app.tuning.cluster), so nothing of it competes for the web process's GIL.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.schemas.tuning import TuningSpec
from app.services.audit import AuditLog
from app.services.errors import Conflict, Invalid, NotFound
from app.services.models import stored_plant
from app.services.schedules import ScheduleService
from app.tuning.cluster import ClusterConfig, attach, close, connect, launch, stop_process
from app.tuning.evaluation import Progress
from app.tuning.runner import execute, submit
from app.tuning.spec import Plan, plan
from app.tuning.store import TuningStore
from app.tuning.work import DaskExecutor, time_responses
from pamcore.plant import PlantParams, plant_preset

log = logging.getLogger("pamlab.tuning")
PUSH_PERIOD_S = 0.2  # progress messages on the WebSocket, at most this often per job
CLUSTER_WAIT_S = 120.0


@dataclass
class _Active:
    cancel: threading.Event = field(default_factory=threading.Event)
    progress: Progress | None = None
    last_push: float = 0.0
    resume: bool = False  # an interrupted Optuna job going on with its study


class TuningService:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        database_url: str,
        broadcast: Any,
        config: ClusterConfig | None = None,
        audit: AuditLog | None = None,
    ) -> None:
        self.store = TuningStore(sessions)
        self.schedules = ScheduleService(sessions, self._schedule_executor, self._schedule_check_later)
        self.database_url = database_url
        self.broadcast = broadcast  # TelemetryHub.broadcast: thread-safe
        self.config = config or ClusterConfig.from_env()
        self.audit = audit
        self._queue: queue.Queue[tuple[int, Plan] | None] = queue.Queue()
        self._active: dict[int, _Active] = {}
        self._lock = threading.Lock()
        self._client: Any = None
        self._cluster: Any = None
        self._ready = threading.Event()
        self._cluster_error: str | None = None
        self._threads: list[threading.Thread] = []
        self.interrupted: list[int] = []
        self._stopping = False

    # lifecycle -------------------------------------------------------------------------------------
    def start(self) -> None:
        self.interrupted = self.store.mark_interrupted()
        if self.interrupted:
            log.warning("tuning jobs the last service left unfinished, marked interrupted: %s", self.interrupted)
        for target, name in ((self._start_cluster, "tuning-cluster"), (self._run_jobs, "tuning-jobs")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)

    def _start_cluster(self) -> None:
        if not self.config.scheduler and self.config.workers <= 0:
            self._cluster_error = "no tuning cluster (PAMLAB_DASK_WORKERS=0)"
            self._ready.set()
            return
        try:
            if self.config.scheduler:
                self._client, _ = connect(self.config)
            else:
                with self._lock:  # stop() sees either no process and _stopping, or the process
                    if self._stopping:
                        raise RuntimeError("the service stopped first")
                    self._cluster = launch(self.config)
                self._client = attach(self._cluster)
        except Exception as exc:
            if self._stopping:
                log.info("the service stopped while its tuning cluster started")
            else:
                log.exception("the tuning cluster did not start")
            self._cluster_error = f"the tuning cluster did not start: {exc}"
        self._ready.set()

    def stop(self) -> None:
        """Jobs still running end `interrupted` with the points they have; queued ones are marked so at the
        next start."""
        with self._lock:
            self._stopping = True
            starting = self._cluster if self._client is None else None
        for active in list(self._active.values()):
            active.cancel.set()
        self._queue.put(None)
        if starting is not None:
            # still starting (seconds; minutes on a loaded machine): end it now, which also ends the
            # start-up thread's wait for it, rather than leave it to finish starting on its own
            stop_process(starting)
        for t in self._threads:
            t.join(timeout=10)
        if self._client is not None:
            try:
                close(self._client, self._cluster)
            except Exception:  # shutting down: nothing to do about a cluster that will not close
                log.exception("closing the tuning cluster")
        elif self._cluster is not None:
            stop_process(self._cluster)

    def health(self) -> dict[str, Any]:
        workers = None
        if self._client is not None:
            try:
                workers = len(self._client.scheduler_info(n_workers=-1)["workers"])
            except Exception:
                workers = 0
        return {
            "ready": self._ready.is_set() and self._cluster_error is None,
            "workers": workers,
            "scheduler": self.config.scheduler or "local",
            "error": self._cluster_error,
            "queued": self._queue.qsize(),
        }

    # requests --------------------------------------------------------------------------------------
    def submit(self, user: Principal, spec: TuningSpec) -> dict[str, Any]:
        request = spec.model_dump(mode="json")
        try:
            spec, stored = self._stored_plant(spec)
            job_id, checked = submit(self.store, user.username, spec, stored)
        except Invalid as exc:
            if self.audit is not None:
                self.audit.now(user.username, "tuning_submit", request, "invalid", str(exc))
            raise
        if self.audit is not None:
            self.audit.now(user.username, "tuning_submit", request, "applied", f"job {job_id}")
        with self._lock:
            self._active[job_id] = _Active()
        self._queue.put((job_id, checked))
        self._push(job_id, "queued", None, force=True)
        return self.get(job_id)

    def resume(self, user: Principal, job_id: int) -> dict[str, Any]:
        """Queue an interrupted Optuna job again: it goes on with its study from the trials it finished."""
        try:
            job = self.store.get(job_id)
            spec, stored = self._stored_plant(TuningSpec.model_validate(job["spec"]))
            checked = plan(spec, stored)
            self.store.requeue(job_id)
        except (Conflict, NotFound) as exc:
            if self.audit is not None:
                self.audit.now(user.username, "tuning_resume", {"job_id": job_id}, "refused", str(exc))
            raise
        if self.audit is not None:
            self.audit.now(user.username, "tuning_resume", {"job_id": job_id}, "applied", f"job {job_id}")
        with self._lock:
            self._active[job_id] = _Active(resume=True)
        self._queue.put((job_id, checked))
        self._push(job_id, "queued", None, force=True)
        return self.get(job_id)

    def cancel(self, user: Principal, job_id: int) -> dict[str, Any]:
        self.store.check_cancellable(job_id)
        with self._lock:
            active = self._active.get(job_id)
        if active is None:
            raise Conflict(f"tuning job {job_id} is not running in this service")
        active.cancel.set()
        if self.audit is not None:
            self.audit.now(user.username, "tuning_cancel", {"job_id": job_id}, "applied", None)
        return self.get(job_id)

    def _stored_plant(self, spec: TuningSpec) -> tuple[TuningSpec, PlantParams | None]:
        """A spec naming a stored model, with its version pinned, and that model's plant."""
        if isinstance(spec.plant, str):
            return spec, None
        plant, found = stored_plant(self.store.sessions, spec.plant.model, spec.plant.version, "plant")
        pinned = spec.plant.model_copy(update={"version": found["version"]})
        return spec.model_copy(update={"plant": pinned}), plant

    def cluster_client(self, wait_s: float) -> Any:
        """The Dask client, once the cluster is up (a start still going on is waited for up to wait_s);
        None without one (app/services/models.py then fits in a process of its own)."""
        self._ready.wait(wait_s)
        return self._client

    def _schedule_executor(self) -> DaskExecutor:
        """A schedule's check runs on the cluster, as jobs do (never in the web process)."""
        if not self._ready.wait(CLUSTER_WAIT_S) or self._client is None:
            raise Conflict(self._cluster_error or "the tuning cluster is not ready: a schedule is checked on it")
        return DaskExecutor(self._client)

    @staticmethod
    def _schedule_check_later(check: Any) -> None:
        # a report-only check waits on the cluster and some hundred runs: not on the save's answer
        threading.Thread(target=check, name="schedule-check", daemon=True).start()

    def get(self, job_id: int, points: bool = False) -> dict[str, Any]:
        out = self.store.get(job_id, with_points=points)
        with self._lock:
            active = self._active.get(job_id)
        if active is not None and active.progress is not None and out["status"] in ("queued", "running"):
            out["progress"] = active.progress.as_dict()
        return out

    def responses(self, job_id: int, payload_kg: float | None = None) -> dict[str, Any]:
        """Time responses of the job's best gains (per metric for a grid), simulated on the cluster."""
        job = self.store.get(job_id)
        result = job["result"]
        if job["status"] != "completed" or result is None:
            raise Conflict(f"tuning job {job_id} is {job['status']}, not completed")
        spec = TuningSpec.model_validate(job["spec"])
        base = {**spec.fixed_gains}
        payloads = result["payloads_kg"]
        payload = payloads[0] if payload_kg is None else payload_kg
        if result["kind"] == "grid":
            per = next((p for p in result["per_payload"] if p["payload_kg"] == payload), None)
            if per is None:
                raise Invalid("payload_kg", f"the job ran at {payloads} kg")
            sets = {f"best {m}": {**base, **per["best"][m]["gains"]} for m in ("nu", "omega", "j")}
        elif result["kind"] == "robust":
            sets = {"best mean J": {**base, **result["best_mean"]["gains"]}}
            sets["best worst-case J"] = {**base, **result["best_worst_case"]["gains"]}
        else:
            best = result.get("best") or (result.get("pareto") or [None])[0]
            if best is None:
                raise Conflict(f"tuning job {job_id} has no best trial")
            sets = {"best": {**base, **best["gains"]}}
        if not self._ready.wait(CLUSTER_WAIT_S) or self._client is None:
            raise Conflict(self._cluster_error or "the tuning cluster is not ready")
        _, stored = self._stored_plant(spec)
        plant = stored if stored is not None else plant_preset(str(spec.plant))
        future = self._client.submit(
            time_responses, spec.controller, sets, payload, spec.trajectory.to_pamcore(), plant
        )
        return future.result(timeout=60)

    def list(self, limit: int = 50, offset: int = 0) -> dict[str, Any]:
        result = self.store.list(limit, offset)
        with self._lock:
            live = {k: v.progress for k, v in self._active.items() if v.progress is not None}
        for job in result["jobs"]:
            if job["id"] in live and job["status"] in ("queued", "running"):
                job["progress"] = live[job["id"]].as_dict()
        return result

    # job thread ------------------------------------------------------------------------------------
    def _run_jobs(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            job_id, checked = item
            active = self._active[job_id]
            try:
                self._run_one(job_id, checked, active)
            finally:
                with self._lock:
                    self._active.pop(job_id, None)

    def _run_one(self, job_id: int, checked: Plan, active: _Active) -> None:
        if active.cancel.is_set():
            # a stop of the service cancels every job it holds; only an operator's cancel is `cancelled`
            status, reason = (
                ("interrupted", "the service stopped before the job started")
                if self._stopping
                else ("cancelled", "cancelled before it started")
            )
            self.store.finish(job_id, status, reason, None, 0.0)
            self._push(job_id, status, None, force=True)
            return
        if not self._ready.wait(CLUSTER_WAIT_S) or self._client is None:
            reason = self._cluster_error or "the tuning cluster is not ready"
            self.store.finish(job_id, "failed", reason, None, 0.0)
            self._push(job_id, "failed", None, force=True)
            return

        def progress(jid: int, p: Progress) -> None:
            active.progress = p
            self._push(jid, "running", p)

        status = execute(
            self.store,
            job_id,
            checked,
            DaskExecutor(self._client),
            self.database_url,
            active.cancel.is_set,
            progress,
            resume=active.resume,
        )
        if status == "cancelled" and self._stopping:
            status = "interrupted"
            elapsed = active.progress.elapsed_s if active.progress is not None else 0.0
            self.store.finish(job_id, status, "the service stopped during the job", None, elapsed)
        self._push(job_id, status, active.progress, force=True)

    def _push(self, job_id: int, status: str, progress: Progress | None, force: bool = False) -> None:
        now = time.monotonic()
        with self._lock:
            active = self._active.get(job_id)
        if active is not None and not force:
            done = progress is not None and progress.done >= progress.total
            if now - active.last_push < PUSH_PERIOD_S and not done:
                return
            active.last_push = now
        message: dict[str, Any] = {"type": "tuning", "job_id": job_id, "status": status}
        if progress is not None:
            message["progress"] = progress.as_dict()
        try:
            self.broadcast(message)
        except Exception:  # a closed hub (shutting down) must not fail the job
            log.debug("tuning progress not pushed", exc_info=True)
