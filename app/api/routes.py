"""REST routes. Each one: validated schema in, one service call, schema out."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Response, status
from fastapi.responses import JSONResponse, StreamingResponse
from fastapi.security import OAuth2PasswordRequestForm

from app.api.deps import Admin, AsyncServicesDep, ClaimedViewer, Operator, ServicesDep, Viewer
from app.schemas import api as s
from app.services.runs import RunQuery, preview
from app.services.users import SignInThrottled, audit_log

router = APIRouter(prefix="/api")


def _ack(ack: object) -> s.AckOut:
    return s.AckOut(seq=ack.seq, tick=ack.tick, applied=ack.applied)  # type: ignore[attr-defined]


@router.get("/health", responses={503: {"description": "a part the service needs is down"}})
def health(svc: ServicesDep) -> JSONResponse:
    report = svc.health.report()
    return JSONResponse(report, status_code=200 if report["ok"] else 503)


@router.post("/auth/token")
def token(svc: ServicesDep, form: Annotated[OAuth2PasswordRequestForm, Depends()]) -> s.TokenOut:
    try:
        user = svc.users.authenticate(form.username, form.password)
    except SignInThrottled as exc:
        raise HTTPException(status.HTTP_429_TOO_MANY_REQUESTS, str(exc)) from None
    if user is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "wrong user name or password", headers={"WWW-Authenticate": "Bearer"}
        )
    return s.TokenOut(access_token=svc.tokens.issue(user), role=user.role, username=user.username)


@router.get("/me")
def me(user: Viewer) -> dict[str, str]:
    return {"username": user.username, "role": user.role}


@router.get("/status")
def get_status(svc: ServicesDep, _user: Viewer) -> s.StatusOut:
    return s.StatusOut(**svc.control.status())


@router.get("/controllers")
def controllers(svc: ServicesDep, _user: Viewer) -> list[s.ControllerInfo]:
    return [s.ControllerInfo(**c) for c in svc.control.controllers()]


@router.put("/controller")
def put_controller(svc: ServicesDep, user: Operator, body: s.ControllerPut) -> s.AckOut:
    return _ack(svc.control.set_controller(user, body.controller, body.gains))


@router.patch("/controller/gains")
def patch_gains(svc: ServicesDep, user: Operator, body: s.GainsPatch) -> s.AckOut:
    return _ack(svc.control.patch_gains(user, body.gains))


@router.post("/runs", status_code=status.HTTP_201_CREATED)
def create_run(svc: ServicesDep, user: Operator, body: s.RunCreate) -> s.RunOut:
    return s.RunOut(**svc.runs.create(user, body))


@router.get("/runs")
def list_runs(
    svc: ServicesDep,
    _user: Viewer,
    controller: s.ControllerName | None = None,
    run_status: Annotated[
        Literal["pending", "running", "completed", "stopped", "aborted", "failed"] | None, Query(alias="status")
    ] = None,
    payload_min_kg: Annotated[float | None, Query(ge=0, le=50, allow_inf_nan=False)] = None,
    payload_max_kg: Annotated[float | None, Query(ge=0, le=50, allow_inf_nan=False)] = None,
    since: datetime | None = None,
    until: datetime | None = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> s.RunList:
    result = svc.runs.search(
        RunQuery(controller, run_status, payload_min_kg, payload_max_kg, since, until, limit, offset)
    )
    return s.RunList(**result)


@router.get("/runs/compare")
def compare_runs(
    svc: ServicesDep,
    _user: Viewer,
    ids: Annotated[str, Query(pattern=r"^\d+(,\d+){0,19}$", description="comma-separated run ids, up to 20")],
) -> s.CompareOut:
    return s.CompareOut(**svc.runs.compare([int(i) for i in ids.split(",")]))


@router.post("/trajectory/preview")
def preview_trajectory(_user: Viewer, body: s.PreviewIn) -> s.PreviewOut:
    return s.PreviewOut(**preview(body.trajectory, body.rate_hz))


@router.get("/runs/{run_id}")
def get_run(svc: ServicesDep, _user: Viewer, run_id: int) -> s.RunOut:
    return s.RunOut(**svc.runs.get(run_id))


@router.get("/runs/{run_id}/telemetry", response_model=None)
def run_telemetry(
    svc: ServicesDep,
    _user: Viewer,
    run_id: int,
    format: Annotated[
        Literal["json", "csv", "mcap"], Query(description="mcap: every sample, for Foxglove and PlotJuggler")
    ] = "json",
    every: Annotated[int, Query(ge=1, le=10_000, description="keep every n-th 1-kHz sample (json, csv)")] = 1,
) -> Response:
    # streamed from a worker thread, piece by piece: a 60 000-sample export never holds the event loop
    if format == "mcap":
        return StreamingResponse(
            svc.runs.telemetry_mcap(run_id),
            media_type="application/x-mcap",
            headers={"Content-Disposition": f'attachment; filename="run-{run_id}.mcap"'},
        )
    if format == "csv":
        return StreamingResponse(
            svc.runs.telemetry_csv(run_id, every),
            media_type="text/csv",
            headers={"Content-Disposition": f'attachment; filename="run-{run_id}.csv"'},
        )
    return StreamingResponse(svc.runs.telemetry_json(run_id, every), media_type="application/json")


@router.post("/runs/{run_id}/stop")
def stop_run(svc: ServicesDep, user: Operator, run_id: int) -> s.AckOut:
    return _ack(svc.control.stop_run(user, run_id))


@router.post("/estop")
async def estop(svc: AsyncServicesDep, user: ClaimedViewer) -> s.AckOut:
    return _ack(await svc.control.estop(user))


@router.post("/reset")
def reset(svc: ServicesDep, user: Operator) -> s.AckOut:
    return _ack(svc.control.reset(user))


@router.post("/lower")
def lower(svc: ServicesDep, user: Operator, body: s.LowerIn | None = None) -> s.AckOut:
    body = body or s.LowerIn()
    return _ack(svc.control.lower(user, body.target_angle_deg, body.rate_deg_s))


@router.post("/sim/payload")
def sim_payload(svc: ServicesDep, user: Operator, body: s.SimPayloadIn) -> s.AckOut:
    return _ack(svc.control.sim_payload(user, body.payload_kg, body.ramp_s))


@router.get("/presets")
def list_presets(svc: ServicesDep, _user: Viewer) -> list[s.PresetOut]:
    return [s.PresetOut(**p) for p in svc.presets.all()]


@router.put("/presets", status_code=status.HTTP_201_CREATED)
def save_preset(svc: ServicesDep, user: Operator, body: s.PresetIn) -> s.PresetOut:
    return s.PresetOut(**svc.presets.save(user, body.name, body.controller, body.gains))


@router.delete("/presets/{preset_id}", status_code=status.HTTP_204_NO_CONTENT)
def delete_preset(svc: ServicesDep, _user: Operator, preset_id: int) -> None:
    svc.presets.delete(preset_id)


@router.get("/audit")
def audit(
    svc: ServicesDep,
    _user: Admin,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> list[dict[str, Any]]:
    return audit_log(svc.users.sessions, limit, offset)


@router.get("/users")
def list_users(svc: ServicesDep, _user: Admin) -> list[s.UserOut]:
    return [s.UserOut(**u) for u in svc.users.all()]


@router.post("/users", status_code=status.HTTP_201_CREATED)
def add_user(svc: ServicesDep, _user: Admin, body: s.UserIn) -> s.UserOut:
    return s.UserOut(**svc.users.add(body.username, body.password, body.role))


@router.delete("/users/{username}", status_code=status.HTTP_204_NO_CONTENT)
def delete_user(svc: ServicesDep, user: Admin, username: str) -> None:
    svc.users.delete(username, by=user)
