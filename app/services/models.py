"""Stored plant models (issue 21, docs/identification.md): identification jobs from recorded runs, kept as
versioned rows of `plant_models`, and the plants they make for replays and tuning.

A request is checked here in full (its runs exist, have samples, its parameters and bounds are real)
before anything is stored; the fit then runs in a job thread that only waits: on the tuning cluster
(Dask) when the service runs one, else in a spawned process of its own (app/services/model_fit.py). The
web process's event loop never computes a fit.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from datetime import UTC, datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.db import models as m
from app.db.plant_models import PlantModel
from app.identify_cli import recorded_run
from app.schemas.models import ModelCreate
from app.services.audit import AuditLog
from app.services.errors import Invalid, NotFound
from app.services.model_fit import fit_in_process, fit_on_cluster, job_arrays
from app.services.recorder import load_samples
from pamcore.identify import DEFAULT_PARAMETERS, PARAMETERS, RecordedRun, check_bounds, check_parameters
from pamcore.params import ParameterError
from pamcore.plant import PLANT_PRESETS, PlantParams, plant_preset
from pamcore.plant_file import plant_with_overrides

log = logging.getLogger("pamlab.models")
FIT_TIMEOUT_S = 900.0
CLUSTER_WAIT_S = 30.0  # a cluster still starting is waited for this long, then the fit runs in a process
UNFINISHED = ("queued", "running")


def _row_out(row: PlantModel) -> dict[str, Any]:
    return {
        "name": row.name,
        "version": row.version,
        "status": row.status,
        "error": row.error,
        "base": row.base,
        "runs": list(row.runs.get("fit", [])),
        "holdout_runs": list(row.runs.get("holdout", [])),
        "requested": row.requested,
        "parameters": row.parameters,
        "intervals": row.intervals,
        "identifiable": row.identifiable,
        "fit": row.fit,
        "overrides": row.overrides,
        "evaluations": row.evaluations,
        "elapsed_s": row.elapsed_s,
        "ran_on": row.ran_on,
        "created_by": row.created_by,
        "created_at": row.created_at,
        "started_at": row.started_at,
        "ended_at": row.ended_at,
    }


def stored_plant(
    sessions: sessionmaker[Session], name: str, version: int | None, field: str = "model"
) -> tuple[PlantParams, dict[str, Any]]:
    """The plant of a preset or of a stored model (its newest fitted version, or `version`), and what it
    is ({"name", "version", "base", "overrides"}); Invalid naming `field` for a name that is neither, a
    version that does not exist or has no fit."""
    if name in PLANT_PRESETS:
        if version is not None:
            raise Invalid(f"{field}.version", f"{name} is a preset: it has no versions")
        return plant_preset(name), {"name": name, "version": None, "base": name, "overrides": {}}
    with sessions() as session:
        query = select(PlantModel).where(PlantModel.name == name)
        if version is None:
            query = query.where(PlantModel.status == "done")
        else:
            query = query.where(PlantModel.version == version)
        row = session.scalars(query.order_by(PlantModel.version.desc()).limit(1)).first()
    if row is None:
        if version is None:
            known = ", ".join(sorted(PLANT_PRESETS))
            raise Invalid(f"{field}.name", f"{name!r} is neither a preset ({known}) nor a stored model with a fit")
        raise Invalid(f"{field}.version", f"model {name} has no version {version}")
    if row.status != "done" or row.overrides is None:
        raise Invalid(f"{field}.version", f"model {name} version {row.version} is {row.status}: it has no fit")
    plant = plant_with_overrides(plant_preset(row.base), row.overrides)
    return plant, {"name": row.name, "version": row.version, "base": row.base, "overrides": row.overrides}


class ModelService:
    def __init__(
        self,
        sessions: sessionmaker[Session],
        audit: AuditLog | None = None,
        cluster: Any = None,  # () -> a Dask client or None (TuningService.cluster_client)
    ) -> None:
        self.sessions = sessions
        self.audit = audit
        self.cluster = cluster
        self._queue: queue.Queue[tuple[int, dict[str, Any]]] = queue.Queue()
        self._thread = threading.Thread(target=self._run_jobs, name="pamlab-identify", daemon=True)
        self.interrupted = self._mark_interrupted()
        self._thread.start()

    def _mark_interrupted(self) -> list[str]:
        """Fits the previous start of the service left queued or running: their process went with it."""
        with self.sessions.begin() as session:
            rows = session.scalars(select(PlantModel).where(PlantModel.status.in_(UNFINISHED))).all()
            for row in rows:
                row.status = "failed"
                row.error = "the service stopped before the fit ended"
                row.ended_at = datetime.now(UTC)
            return [f"{r.name} v{r.version}" for r in rows]

    # requests --------------------------------------------------------------------------------------
    def create(self, user: Principal, body: ModelCreate) -> dict[str, Any]:
        request = body.model_dump(mode="json")
        try:
            job = self._job(body)
        except Invalid as exc:
            if self.audit is not None:
                self.audit.now(user.username, "model_create", request, "invalid", str(exc))
            raise
        row_id, out = self._insert(user, body, job)
        if self.audit is not None:
            self.audit.now(user.username, "model_create", request, "applied", f"model {out['name']} v{out['version']}")
        self._queue.put((row_id, job))
        return out

    def _insert(self, user: Principal, body: ModelCreate, job: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        for _ in range(5):  # two fits of one name at once: the loser of the unique (name, version) takes the next
            try:
                with self.sessions.begin() as session:
                    latest = session.scalar(select(func.max(PlantModel.version)).where(PlantModel.name == body.name))
                    row = PlantModel(
                        name=body.name,
                        version=(latest or 0) + 1,
                        base=body.base,
                        status="queued",
                        requested={
                            "parameters": list(job["parameters"]),
                            "bounds": {k: list(v) for k, v in job["bounds"].items()},
                            "starts": body.starts,
                            "seed": body.seed,
                        },
                        runs={"fit": list(body.runs), "holdout": list(body.holdout_runs)},
                        created_by=user.username,
                    )
                    session.add(row)
                    session.flush()
                    return row.id, _row_out(row)
            except IntegrityError:
                continue
        raise RuntimeError(f"could not number a new version of {body.name}")

    def _job(self, body: ModelCreate) -> dict[str, Any]:
        """Everything the fit needs, checked; Invalid naming the field otherwise."""
        if body.base not in PLANT_PRESETS:
            raise Invalid("base", f"{body.base!r} is not a plant preset ({', '.join(sorted(PLANT_PRESETS))})")
        if body.name in PLANT_PRESETS:
            raise Invalid("name", f"{body.name} is a preset's name: a stored model needs a name of its own")
        for field, ids in (("runs", body.runs), ("holdout_runs", body.holdout_runs)):
            for k, run_id in enumerate(ids):
                if run_id in ids[:k]:
                    raise Invalid(f"{field}.{k}", f"run {run_id} is named twice")
        for k, run_id in enumerate(body.holdout_runs):
            if run_id in body.runs:
                raise Invalid(f"holdout_runs.{k}", f"run {run_id} is also in runs: a held-out run must not be fitted")
        names = list(body.parameters) if body.parameters is not None else list(DEFAULT_PARAMETERS)
        for k, name in enumerate(names):
            if name not in PARAMETERS:
                raise Invalid(f"parameters.{k}", f"{name!r} is not a parameter; known: {', '.join(sorted(PARAMETERS))}")
        try:
            chosen = check_parameters(names)
            bounds = check_bounds(plant_preset(body.base), chosen, {k: (v[0], v[1]) for k, v in body.bounds.items()})
        except ParameterError as exc:
            raise Invalid(exc.field, exc.reason) from None
        with self.sessions() as session:
            runs = [self._recorded(session, "runs", k, i) for k, i in enumerate(body.runs)]
            holdout = [self._recorded(session, "holdout_runs", k, i) for k, i in enumerate(body.holdout_runs)]
        return {
            "runs": [job_arrays(r) for r in runs],
            "holdout": [job_arrays(r) for r in holdout],
            "base": body.base,
            "parameters": chosen,
            "bounds": bounds,
            "starts": body.starts,
            "seed": body.seed,
        }

    @staticmethod
    def _recorded(session: Session, field: str, k: int, run_id: int) -> RecordedRun:
        where = f"{field}.{k}"
        run = session.get(m.Run, run_id)
        if run is None:
            raise Invalid(where, f"no run {run_id}")
        if run.status in ("pending", "running"):
            raise Invalid(where, f"run {run_id} is {run.status}: only a run that has ended is fitted")
        try:
            return recorded_run(run_id, load_samples(session, run_id), run.start_tick)
        except ParameterError as exc:
            # "run 3 has no recorded samples", or RecordedRun's "run 3.t: has 40 samples; ... needs 100"
            raise Invalid(where, exc.reason if exc.field.startswith("--") else f"{exc.field}: {exc.reason}") from None

    def newest(self) -> dict[str, Any]:
        """Each name's newest version."""
        with self.sessions() as session:
            newest = (
                select(PlantModel.name, func.max(PlantModel.version).label("version"))
                .group_by(PlantModel.name)
                .subquery()
            )
            rows = session.scalars(
                select(PlantModel)
                .join(newest, (PlantModel.name == newest.c.name) & (PlantModel.version == newest.c.version))
                .order_by(PlantModel.name)
            ).all()
            models = [_row_out(r) for r in rows]
        return {"total": len(models), "models": models}

    def get(self, name: str, version: int | None = None) -> dict[str, Any]:
        with self.sessions() as session:
            query = select(PlantModel).where(PlantModel.name == name)
            if version is not None:
                query = query.where(PlantModel.version == version)
            row = session.scalars(query.order_by(PlantModel.version.desc()).limit(1)).first()
            if row is None:
                raise NotFound(f"model {name}" + (f" version {version}" if version is not None else ""))
            return _row_out(row)

    def versions(self, name: str) -> list[dict[str, Any]]:
        with self.sessions() as session:
            rows = session.scalars(
                select(PlantModel).where(PlantModel.name == name).order_by(PlantModel.version.desc())
            ).all()
            if not rows:
                raise NotFound(f"model {name}")
            return [_row_out(r) for r in rows]

    def plant(self, name: str, version: int | None, field: str = "model") -> tuple[PlantParams, dict[str, Any]]:
        return stored_plant(self.sessions, name, version, field)

    def wait(self, name: str, version: int, timeout_s: float) -> dict[str, Any]:
        """The model once its fit has ended (for the command line and tests)."""
        deadline = time.monotonic() + timeout_s
        while True:
            out = self.get(name, version)
            if out["status"] not in UNFINISHED or time.monotonic() > deadline:
                return out
            time.sleep(0.1)

    # job thread ------------------------------------------------------------------------------------
    def _run_jobs(self) -> None:
        while True:
            row_id, job = self._queue.get()
            try:
                self._run_one(row_id, job)
            except Exception:  # the thread serves every later job too
                log.exception("identification job %s", row_id)

    def _set(self, row_id: int, **values: Any) -> None:
        with self.sessions.begin() as session:
            row = session.get(PlantModel, row_id)
            if row is not None:
                for key, value in values.items():
                    setattr(row, key, value)

    def _run_one(self, row_id: int, job: dict[str, Any]) -> None:
        client = self.cluster(CLUSTER_WAIT_S) if self.cluster is not None else None
        ran_on = "cluster" if client is not None else "process"
        self._set(row_id, status="running", started_at=datetime.now(UTC), ran_on=ran_on)
        try:
            if client is not None:
                result = fit_on_cluster(client, job, FIT_TIMEOUT_S)
            else:
                result = fit_in_process(job, FIT_TIMEOUT_S)
        except Exception as exc:
            log.warning("identification job %s failed: %s", row_id, exc)
            self._set(row_id, status="failed", error=f"{exc}"[:2000], ended_at=datetime.now(UTC))
            return
        self._set(
            row_id,
            status="done",
            parameters=result["parameters"],
            intervals=result["intervals"],
            identifiable=result["identifiable"],
            fit=result["fit"],
            overrides=result["overrides"],
            evaluations=result["evaluations"],
            elapsed_s=result["elapsed_s"],
            ended_at=datetime.now(UTC),
        )
