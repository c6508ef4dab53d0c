"""Tuning routes: submit (operator), list, read, cancel, resume. Each: schema in, one service call, schema out."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Path, Query, Request, status

from app.api.deps import Operator, Viewer
from app.schemas.common import MAX_ID, MAX_OFFSET, errors
from app.schemas.motion import PAYLOAD_MAX_KG
from app.schemas.tuning import JobList, JobOut, ScheduleIn, ScheduleOut, TuningSpec
from app.services.tuning import TuningService

router = APIRouter(prefix="/api/tuning", tags=["tuning"])
JobIdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
ScheduleName = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[\w .+-]+$")]
READ = errors(401)
READ_ONE = errors(401, 404, 422)
CHANGE = errors(401, 403, 404, 409, 413, 422)


def tuning_service(request: Request) -> TuningService:
    return request.app.state.tuning


TuningDep = Annotated[TuningService, Depends(tuning_service)]


@router.post("", status_code=status.HTTP_201_CREATED, responses=CHANGE)
def submit_job(svc: TuningDep, user: Operator, body: TuningSpec) -> JobOut:
    return JobOut(**svc.submit(user, body))


@router.get("", responses=errors(401, 422))
def list_jobs(
    svc: TuningDep,
    _user: Viewer,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=MAX_OFFSET)] = 0,
) -> JobList:
    return JobList(**svc.list(limit, offset))


@router.get("/cluster", responses=READ)
def cluster(svc: TuningDep, _user: Viewer) -> dict[str, object]:
    return svc.health()


@router.post("/schedules", status_code=status.HTTP_201_CREATED, responses=CHANGE)
def save_schedule(svc: TuningDep, user: Operator, body: ScheduleIn) -> ScheduleOut:
    return ScheduleOut(**svc.schedules.save(user, body))


@router.get("/schedules", responses=READ)
def list_schedules(svc: TuningDep, _user: Viewer) -> list[ScheduleOut]:
    return [ScheduleOut(**r) for r in svc.schedules.latest()]


@router.get("/schedules/{name}", responses=READ_ONE)
def schedule_versions(svc: TuningDep, _user: Viewer, name: ScheduleName) -> list[ScheduleOut]:
    return [ScheduleOut(**r) for r in svc.schedules.versions(name)]


@router.get("/{job_id}", responses=READ_ONE)
def get_job(
    svc: TuningDep,
    _user: Viewer,
    job_id: JobIdPath,
    points: Annotated[bool, Query(description="include every evaluated point")] = False,
) -> JobOut:
    return JobOut(**svc.get(job_id, points))


@router.get("/{job_id}/responses", responses=READ_ONE)
def job_responses(
    svc: TuningDep,
    _user: Viewer,
    job_id: JobIdPath,
    payload_kg: Annotated[float | None, Query(ge=0, le=PAYLOAD_MAX_KG, allow_inf_nan=False)] = None,
) -> dict[str, object]:
    return svc.responses(job_id, payload_kg)


@router.post("/{job_id}/cancel", responses=CHANGE)
def cancel_job(svc: TuningDep, user: Operator, job_id: JobIdPath) -> JobOut:
    return JobOut(**svc.cancel(user, job_id))


@router.post("/{job_id}/resume", responses=CHANGE)
def resume_job(svc: TuningDep, user: Operator, job_id: JobIdPath) -> JobOut:
    """Go on with an interrupted Optuna job's study (409 for any other job)."""
    return JobOut(**svc.resume(user, job_id))
