"""Payload-scheduled gains: stored and versioned (a new version for each save under a name), made by hand
or from a finished tuning job's best gains per payload, checked through pamcore.gain_schedule.

Each save is checked between its knots (CHECK_PAYLOADS_KG, 0-45 kg by 1 kg) against every fixed gain set
it came from (each knot's set, and a job's best set over its payloads), all simulated with pamcore's
scored kernel on the tuning cluster on the job's trajectory and plant; where the schedule's interpolated
gains lose, a knot is added when the save asks for it (add_knots; pamcore.gain_schedule.refine_schedule),
and the record says what was added and, if it still loses somewhere, where.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import TypeAdapter
from sqlalchemy import func, select
from sqlalchemy.orm import Session, sessionmaker

from app.auth import Principal
from app.db.tuning import GainScheduleRecord, TuningJob
from app.schemas.motion import LiftHoldReturnSpec, TrajectorySpec
from app.schemas.tuning import ScheduleIn
from app.services.errors import Invalid, NotFound
from app.tuning.spec import DT
from app.tuning.work import Executor, chunk_size, make_chunks
from pamcore.batch import NU, OMEGA
from pamcore.controllers.gains import Gains, pack, with_changes
from pamcore.controllers.registry import controller_class
from pamcore.gain_schedule import GainSchedule, ScheduleCheck, refine_schedule
from pamcore.params import ParameterError
from pamcore.plant import plant_preset

CHECK_PAYLOADS_KG = tuple(float(m) for m in range(0, 46))
MAX_KNOTS = 46  # every checked payload a knot: it cannot lose anywhere then
TRAJECTORY: TypeAdapter[Any] = TypeAdapter(TrajectorySpec)
# what a check simulates: a job's own trajectory, plant, seed and J weights, or these (TuningSpec's defaults)
DEFAULT_SETTING: dict[str, Any] = {"trajectory": None, "plant": "paper-sim", "seed": 0, "w_nu": 0.25, "w_omega": 0.75}


def _record_dict(r: GainScheduleRecord) -> dict[str, Any]:
    return {
        "id": r.id,
        "name": r.name,
        "version": r.version,
        "controller": r.controller,
        "payloads_kg": r.points["payloads_kg"],
        "gains": r.points["gains"],
        "slew_s": r.points.get("slew_s", 1.0),
        "check": r.points.get("check"),
        "source_job_id": r.source_job_id,
        "created_by": r.created_by,
        "created_at": r.created_at,
    }


def best_fixed(job: TuningJob) -> dict[str, float | None] | None:
    """A job's best single gain set over all its payloads (grid: lowest mean J; robust: lowest mean J)."""
    result = job.result or {}
    best = result.get("best_over_payloads") or result.get("best_mean")
    return None if best is None else {**result.get("base_gains", {}), **best["gains"]}


def _check_dict(
    check: ScheduleCheck, added: list[float], replaced: list[float], fixed_names: list[str]
) -> dict[str, Any]:
    losses = check.losses_kg
    if not losses:
        summary = "at least as good as the best fixed set at every payload checked (0-45 kg by 1 kg)"
    else:
        worst = max(range(len(check.payloads_kg)), key=lambda k: check.j_scheduled[k] - check.j_best_fixed[k])
        summary = (
            f"worse than the best fixed set at {len(losses)} payloads ({', '.join(f'{m:g}' for m in losses)} kg); "
            f"most at {check.payloads_kg[worst]:g} kg: J {check.j_scheduled[worst]:.4g} against "
            f"{check.j_best_fixed[worst]:.4g} ({fixed_names[check.best_fixed[worst]]})"
        )
    return {
        "at_least_as_good": check.at_least_as_good,
        "summary": summary,
        "added_knots_kg": added,
        "replaced_knots_kg": replaced,
        "losses_kg": list(losses),
        "fixed_sets": fixed_names,
        "payloads_kg": list(check.payloads_kg),
        "j_scheduled": list(check.j_scheduled),
        "j_best_fixed": list(check.j_best_fixed),
        "best_fixed": [fixed_names[i] for i in check.best_fixed],
    }


def kernel_score(
    controller: str, setting: dict[str, Any], executor: Executor
) -> Callable[[list[Gains], np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """(gain sets, payloads) -> (nu, omega) of each run: pamcore's scored batch in chunks on the executor."""
    cls = controller_class(controller)
    shape = setting["trajectory"]
    trajectory = (LiftHoldReturnSpec() if shape is None else TRAJECTORY.validate_python(shape)).to_pamcore()
    plant, seed = plant_preset(setting["plant"]), int(setting["seed"])
    model = cls(cls.gains_type())

    def score(gains: list[Gains], payloads_kg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rows = np.stack([pack(g) for g in gains])
        n = rows.shape[0]
        chunks = make_chunks(
            model.kind,
            model.model_vector,
            rows,
            [plant],
            np.zeros(n, dtype=np.int64),
            np.asarray(payloads_kg, dtype=float),
            trajectory,
            size=chunk_size(n, executor.workers),
            seed=seed,
            dt=DT,
        )
        scores = np.full((n, 4), np.nan)

        def done(chunk: Any, values: np.ndarray) -> None:
            scores[chunk.first : chunk.first + chunk.runs] = values

        executor.run(chunks, done, lambda: False)
        return scores[:, NU], scores[:, OMEGA]

    return score


def best_per_payload(job: TuningJob, metric: str) -> tuple[str, list[tuple[float, dict[str, float | None]]]]:
    """(controller, [(payload, full gains)]) of a finished grid or robust job."""
    if job.status != "completed" or job.result is None:
        raise Invalid("from_job", f"tuning job {job.id} is {job.status}, not completed")
    result = job.result
    base = result.get("base_gains", {})
    if result["kind"] == "grid":
        if metric != "j":
            raise Invalid("metric", "a grid job has its J optimum per payload (metric j)")
        rows = [(p["payload_kg"], p["best"]["j"]["gains"]) for p in result["per_payload"]]
    elif result["kind"] == "robust":
        if metric == "worst_j":
            raise Invalid("metric", "a robust job's worst case is over all payloads; per payload it has mean J")
        rows = [(p["payload_kg"], p["gains"]) for p in result["best_per_payload"]]
    else:
        raise Invalid("from_job", "an optuna job has one optimum over its payloads, not one per payload")
    return job.controller, [(float(m), {**base, **g}) for m, g in rows]


PENDING = {"status": "pending", "summary": "being checked on the tuning cluster (0-45 kg by 1 kg)"}


class ScheduleService:
    """executor: where a save's check runs (the tuning cluster in the service), called once per check;
    later: runs a report-only check after the save has answered (a thread in the service; None: before
    answering). A save that adds knots is checked before it is stored, since the check makes its knots."""

    def __init__(
        self,
        sessions: sessionmaker[Session],
        executor: Callable[[], Executor] | None = None,
        later: Callable[[Callable[[], None]], None] | None = None,
    ) -> None:
        self.sessions = sessions
        self.executor = executor
        self.later = later

    def save(self, user: Principal, spec: ScheduleIn) -> dict[str, Any]:
        rows: list[tuple[float, dict[str, float | None]]]
        fixed_rows: list[tuple[str, dict[str, float | None]]] = []
        setting = dict(DEFAULT_SETTING)
        with self.sessions() as s:
            if spec.from_job is not None:
                job = s.get(TuningJob, spec.from_job)
                if job is None:
                    raise NotFound(f"tuning job {spec.from_job}")
                controller, rows = best_per_payload(job, spec.metric)
                best = best_fixed(job)
                if best is not None:
                    fixed_rows.append((f"job {job.id}'s best over its payloads", best))
                setting.update({k: job.spec.get(k, v) for k, v in DEFAULT_SETTING.items()})
            else:
                assert spec.controller is not None and spec.points is not None
                controller = spec.controller
                rows = [(p.payload_kg, dict(p.gains)) for p in spec.points]
        rows.sort(key=lambda r: r[0])
        cls = controller_class(controller)
        try:
            gains = tuple(with_changes(cls.gains_type(), g) for _, g in rows)
            checked = GainSchedule(payloads_kg=tuple(m for m, _ in rows), gains=gains, slew_s=spec.slew_s)
        except ParameterError as exc:
            raise Invalid(f"points.{exc.field}", exc.reason) from None
        fixed = [with_changes(cls.gains_type(), g) for _, g in fixed_rows]
        names = [name for name, _ in fixed_rows]
        for m, g in zip(checked.payloads_kg, checked.gains, strict=True):
            if g not in fixed:
                fixed.append(g)
                names.append(f"the {m:g}-kg knot's set")

        def run_check(schedule: GainSchedule, add: bool) -> tuple[GainSchedule, dict[str, Any]]:
            assert self.executor is not None
            score = kernel_score(controller, setting, self.executor())
            refined, result, added, replaced = refine_schedule(
                schedule,
                fixed,
                CHECK_PAYLOADS_KG,
                score,
                w_nu=float(setting["w_nu"]),
                w_omega=float(setting["w_omega"]),
                max_knots=MAX_KNOTS if add else len(schedule.payloads_kg),
                replace_knots=add,
            )
            return refined, {"status": "checked", **_check_dict(result, added, replaced, names)}

        check: dict[str, Any] | None = None
        if self.executor is not None and spec.add_knots:
            checked, check = run_check(checked, True)
        elif self.executor is not None:
            check = dict(PENDING)
        with self.sessions.begin() as s:
            last = s.scalar(select(func.max(GainScheduleRecord.version)).where(GainScheduleRecord.name == spec.name))
            record = GainScheduleRecord(
                name=spec.name,
                version=(last or 0) + 1,
                controller=controller,
                points={
                    "payloads_kg": list(checked.payloads_kg),
                    "gains": [cls(g).describe_gains() for g in checked.gains],
                    "slew_s": checked.slew_s,
                    "check": check,
                },
                source_job_id=spec.from_job,
                created_by=user.username,
            )
            s.add(record)
            s.flush()
            out = _record_dict(record)
        if check is not None and check["status"] == "pending":
            as_saved = checked

            def report() -> None:
                try:
                    found = run_check(as_saved, False)[1]
                except Exception as exc:  # the record says why it has no check; the save stands
                    found = {"status": "not checked", "summary": f"{type(exc).__name__}: {exc}"}
                self._set_check(out["id"], found)

            if self.later is None:
                report()
                return self.record(out["id"])
            self.later(report)
        return out

    def _set_check(self, record_id: int, check: dict[str, Any]) -> None:
        with self.sessions.begin() as s:
            record = s.get(GainScheduleRecord, record_id)
            if record is not None:
                record.points = {**record.points, "check": check}

    def record(self, record_id: int) -> dict[str, Any]:
        with self.sessions() as s:
            record = s.get(GainScheduleRecord, record_id)
            if record is None:
                raise NotFound(f"gain schedule record {record_id}")
            return _record_dict(record)

    def latest(self) -> list[dict[str, Any]]:
        with self.sessions() as s:
            newest = (
                select(GainScheduleRecord.name, func.max(GainScheduleRecord.version).label("v"))
                .group_by(GainScheduleRecord.name)
                .subquery()
            )
            rows = s.scalars(
                select(GainScheduleRecord)
                .join(newest, (GainScheduleRecord.name == newest.c.name) & (GainScheduleRecord.version == newest.c.v))
                .order_by(GainScheduleRecord.name)
            )
            return [_record_dict(r) for r in rows]

    def versions(self, name: str) -> list[dict[str, Any]]:
        with self.sessions() as s:
            rows = list(
                s.scalars(
                    select(GainScheduleRecord)
                    .where(GainScheduleRecord.name == name)
                    .order_by(GainScheduleRecord.version)
                )
            )
        if not rows:
            raise NotFound(f"gain schedule {name!r}")
        return [_record_dict(r) for r in rows]

    def schedule(self, name: str, version: int | None = None) -> GainSchedule:
        """The pamcore schedule of a stored version (the latest by default), for the control process."""
        rows = self.versions(name)
        row = rows[-1] if version is None else next((r for r in rows if r["version"] == version), None)
        if row is None:
            raise NotFound(f"gain schedule {name!r} version {version}")
        cls = controller_class(row["controller"])
        gains = tuple(with_changes(cls.gains_type(), g) for g in row["gains"])
        return GainSchedule(payloads_kg=tuple(row["payloads_kg"]), gains=gains, slew_s=row["slew_s"])
