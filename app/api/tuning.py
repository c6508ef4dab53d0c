"""Tuning routes: submit (operator), list, read, cancel. Each: schema in, one service call, schema out."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request, status

from app.api.deps import Operator, Viewer
from app.schemas.tuning import JobList, JobOut, ScheduleIn, ScheduleOut, TuningSpec
from app.services.tuning import TuningService

router = APIRouter(prefix="/api/tuning", tags=["tuning"])


def tuning_service(request: Request) -> TuningService:
    return request.app.state.tuning


TuningDep = Annotated[TuningService, Depends(tuning_service)]


@router.post("", status_code=status.HTTP_201_CREATED)
def submit_job(svc: TuningDep, user: Operator, body: TuningSpec) -> JobOut:
    return JobOut(**svc.submit(user, body))


@router.get("")
def list_jobs(
    svc: TuningDep,
    _user: Viewer,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> JobList:
    return JobList(**svc.list(limit, offset))


@router.get("/cluster")
def cluster(svc: TuningDep, _user: Viewer) -> dict[str, object]:
    return svc.health()


@router.post("/schedules", status_code=status.HTTP_201_CREATED)
def save_schedule(svc: TuningDep, user: Operator, body: ScheduleIn) -> ScheduleOut:
    return ScheduleOut(**svc.schedules.save(user, body))


@router.get("/schedules")
def list_schedules(svc: TuningDep, _user: Viewer) -> list[ScheduleOut]:
    return [ScheduleOut(**r) for r in svc.schedules.latest()]


@router.get("/schedules/{name}")
def schedule_versions(svc: TuningDep, _user: Viewer, name: str) -> list[ScheduleOut]:
    return [ScheduleOut(**r) for r in svc.schedules.versions(name)]


@router.get("/{job_id}")
def get_job(
    svc: TuningDep,
    _user: Viewer,
    job_id: int,
    points: Annotated[bool, Query(description="include every evaluated point")] = False,
) -> JobOut:
    return JobOut(**svc.get(job_id, points))


@router.get("/{job_id}/responses")
def job_responses(
    svc: TuningDep,
    _user: Viewer,
    job_id: int,
    payload_kg: Annotated[float | None, Query(ge=0, le=50, allow_inf_nan=False)] = None,
) -> dict[str, object]:
    return svc.responses(job_id, payload_kg)


@router.post("/{job_id}/cancel")
def cancel_job(svc: TuningDep, user: Operator, job_id: int) -> JobOut:
    return JobOut(**svc.cancel(user, job_id))
