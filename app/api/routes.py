"""REST routes. Each one: validated schema in, one service call, schema out."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request, Response, status
from fastapi.responses import JSONResponse, StreamingResponse
from fastapi.security import OAuth2PasswordRequestForm

from app.api.deps import Admin, AsyncServicesDep, ClaimedViewer, Operator, ServicesDep, Viewer
from app.auth import HashingBusy
from app.schemas import api as s
from app.schemas import common as sc
from app.schemas import gains as sg
from app.schemas import users as su
from app.schemas.common import errors
from app.schemas.motion import PAYLOAD_MAX_KG
from app.services.audit import AuditQuery, audit_log
from app.services.runs import RunQuery
from app.services.sign_in_throttle import SignInThrottled

RunIdPath = Annotated[int, Path(ge=1, le=sc.MAX_ID)]
PresetIdPath = Annotated[int, Path(ge=1, le=sc.MAX_ID)]
UserNamePath = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]
PayloadQuery = Annotated[float | None, Query(ge=0, le=PAYLOAD_MAX_KG, allow_inf_nan=False)]
# what each kind of route can answer besides success (every GET: 422 for a query parameter it does not take)
READ = errors(401, 422)
READ_ONE = errors(401, 404, 422)
QUERY = errors(401, 422)
COMMAND = errors(401, 403, 409, 413, 422, 503)
EDIT = errors(401, 403, 409, 413, 422)

router = APIRouter(prefix="/api")


def _ack(ack: object) -> s.AckOut:
    return s.AckOut(seq=ack.seq, tick=ack.tick, applied=ack.applied)  # type: ignore[attr-defined]


@router.get("/health", responses={503: {"description": "a part the service needs is down"}, **errors(422)})
def health(svc: ServicesDep) -> JSONResponse:
    report = svc.health.report()
    return JSONResponse(report, status_code=200 if report["ok"] else 503)


@router.post("/auth/token", responses=errors(401, 413, 422, 429, 503))
def token(request: Request, svc: ServicesDep, form: Annotated[OAuth2PasswordRequestForm, Depends()]) -> su.TokenOut:
    client = request.client.host if request.client else "unknown"
    try:
        user = svc.users.authenticate(form.username, form.password, client)
    except SignInThrottled as exc:
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS, str(exc), headers={"Retry-After": str(math.ceil(exc.retry_after_s))}
        ) from None
    except HashingBusy as exc:
        raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, str(exc), headers={"Retry-After": "1"}) from None
    if user is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "wrong user name or password", headers={"WWW-Authenticate": "Bearer"}
        )
    return su.TokenOut(access_token=svc.tokens.issue(user), role=user.role, username=user.username)


@router.post("/auth/logout-all", status_code=status.HTTP_204_NO_CONTENT, responses=errors(401, 404))
def logout_all(svc: ServicesDep, user: Viewer) -> None:
    """Sign out everywhere: every token of the caller, this one included, is refused from now on."""
    svc.users.sign_out_everywhere(user)


@router.get("/me", responses=READ)
def me(user: Viewer) -> su.MeOut:
    return su.MeOut.model_validate({"username": user.username, "role": user.role})


@router.post("/ws-ticket", responses=errors(401))
def ws_ticket(svc: ServicesDep, user: Viewer) -> su.TicketOut:
    """A single-use ticket for /ws/telemetry?ticket=…: the bearer token itself never rides in a URL."""
    ticket, lifetime_s = svc.tickets.issue(user)
    return su.TicketOut(ticket=ticket, expires_in_s=lifetime_s)


@router.get("/status", responses=READ)
def get_status(svc: ServicesDep, _user: Viewer) -> s.StatusOut:
    return s.StatusOut(**svc.control.status())


@router.get("/controllers", responses=READ)
def controllers(svc: ServicesDep, _user: Viewer) -> list[sg.ControllerInfo]:
    return [sg.ControllerInfo(**c) for c in svc.control.controllers()]


@router.put("/controller", responses=COMMAND)
def put_controller(svc: ServicesDep, user: Operator, body: sg.ControllerPutIn) -> s.AckOut:
    return _ack(svc.control.set_controller(user, body.controller, body.gains))


@router.patch("/controller/gains", responses=COMMAND)
def patch_gains(svc: ServicesDep, user: Operator, body: sg.GainsPatch) -> s.AckOut:
    return _ack(svc.control.patch_gains(user, body.gains))


@router.post("/runs", status_code=status.HTTP_201_CREATED, responses=COMMAND)
def create_run(svc: ServicesDep, user: Operator, body: s.RunCreateIn) -> s.RunOut:
    return s.RunOut(**svc.runs.create(user, body))


@router.get("/runs", responses=QUERY)
def list_runs(
    svc: ServicesDep,
    _user: Viewer,
    controller: sg.ControllerName | None = None,
    run_status: Annotated[s.RunStatus | None, Query(alias="status")] = None,
    payload_min_kg: PayloadQuery = None,
    payload_max_kg: PayloadQuery = None,
    since: Annotated[sc.QueryDatetime | None, Query(description="RFC 3339, with its offset")] = None,
    until: Annotated[sc.QueryDatetime | None, Query(description="RFC 3339, with its offset")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0, le=sc.MAX_OFFSET)] = 0,
) -> s.RunList:
    result = svc.runs.search(
        RunQuery(controller, run_status, payload_min_kg, payload_max_kg, since, until, limit, offset)
    )
    return s.RunList(**result)


@router.get("/runs/compare", responses=READ_ONE)
def compare_runs(svc: ServicesDep, _user: Viewer, ids: Annotated[sc.RunIds, Query()]) -> s.CompareOut:
    return s.CompareOut(**svc.runs.compare(ids))  # type: ignore[arg-type]  # RunIds validates to a list


@router.post("/trajectory/preview", responses=errors(401, 413, 422))
def preview_trajectory(svc: ServicesDep, _user: Viewer, body: s.PreviewIn) -> s.PreviewOut:
    return s.PreviewOut(**svc.runs.preview(body))


@router.get("/runs/{run_id}", responses=READ_ONE)
def get_run(svc: ServicesDep, _user: Viewer, run_id: RunIdPath) -> s.RunOut:
    return s.RunOut(**svc.runs.get(run_id))


@router.get(
    "/runs/{run_id}/telemetry",
    response_model=None,
    responses={
        200: {
            "description": "The run's samples: columns of JSON numbers (null where not finite), CSV, or MCAP",
            "content": {
                "application/json": {"schema": s.TelemetryOut.model_json_schema()},
                "text/csv": {"schema": {"type": "string"}},
                "application/x-mcap": {"schema": {"type": "string", "format": "binary"}},
            },
        },
        **READ_ONE,
    },
)
def run_telemetry(
    svc: ServicesDep,
    _user: Viewer,
    run_id: RunIdPath,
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


@router.post("/runs/{run_id}/stop", responses=COMMAND)
def stop_run(svc: ServicesDep, user: Operator, run_id: RunIdPath) -> s.AckOut:
    return _ack(svc.control.stop_run(user, run_id))


@router.post("/estop", responses=errors(401, 403, 409, 413, 503))
async def estop(svc: AsyncServicesDep, user: ClaimedViewer) -> s.AckOut:
    return _ack(await svc.control.estop(user))


@router.post("/reset", responses=COMMAND)
def reset(svc: ServicesDep, user: Operator) -> s.AckOut:
    return _ack(svc.control.reset(user))


@router.post("/lower", responses=COMMAND)
def lower(svc: ServicesDep, user: Operator, body: s.LowerIn | None = None) -> s.AckOut:
    body = body or s.LowerIn()
    return _ack(svc.control.lower(user, body.target_angle_deg, body.rate_deg_s))


@router.post("/move", responses=COMMAND)
def move(svc: ServicesDep, user: Operator, body: s.MoveIn) -> s.AckOut:
    return _ack(svc.control.move(user, body.angle_deg, body.rate_deg_s))


@router.post("/sim/payload", responses=COMMAND)
def sim_payload(svc: ServicesDep, user: Operator, body: s.SimPayloadIn) -> s.AckOut:
    return _ack(svc.control.sim_payload(user, body.payload_kg, body.ramp_s))


@router.get("/presets", responses=READ)
def list_presets(svc: ServicesDep, _user: Viewer) -> list[s.PresetOut]:
    return [s.PresetOut(**p) for p in svc.presets.all()]


@router.put("/presets", status_code=status.HTTP_201_CREATED, responses=EDIT)
def save_preset(svc: ServicesDep, user: Operator, body: s.PresetInOne) -> s.PresetOut:
    return s.PresetOut(**svc.presets.save(user, body.name, body.controller, body.gains))


@router.delete("/presets/{preset_id}", status_code=status.HTTP_204_NO_CONTENT, responses=errors(401, 403, 404, 422))
def delete_preset(svc: ServicesDep, user: Operator, preset_id: PresetIdPath) -> None:
    svc.presets.delete(user, preset_id)


@router.get("/audit", responses=errors(401, 403, 422))
def audit(
    svc: ServicesDep,
    _user: Admin,
    since: Annotated[sc.QueryDatetime | None, Query(description="RFC 3339, with its offset")] = None,
    until: Annotated[sc.QueryDatetime | None, Query(description="RFC 3339, with its offset")] = None,
    actor: Annotated[str | None, Query(min_length=1, max_length=64, description="who: a user name, or -")] = None,
    action: Annotated[str | None, Query(min_length=1, max_length=64, description="e.g. set_gains")] = None,
    outcome: su.AuditOutcome | None = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=sc.MAX_OFFSET)] = 0,
) -> list[su.AuditOut]:
    query = AuditQuery(since, until, actor, action, outcome, limit, offset)
    return [su.AuditOut(**a) for a in audit_log(svc.users.sessions, query)]


@router.get("/users", responses=errors(401, 403, 422))
def list_users(svc: ServicesDep, _user: Admin) -> list[su.UserOut]:
    return [su.UserOut(**u) for u in svc.users.all()]


@router.post("/users", status_code=status.HTTP_201_CREATED, responses=EDIT)
def add_user(svc: ServicesDep, user: Admin, body: su.UserIn) -> su.UserOut:
    return su.UserOut(**svc.users.add(body.username, body.password, body.role, by=user.username))


@router.patch("/users/{username}", responses=errors(401, 403, 404, 409, 413, 422))
def update_user(svc: ServicesDep, user: Admin, username: UserNamePath, body: su.UserPatch) -> su.UserOut:
    return su.UserOut(**svc.users.update(username, user.username, role=body.role, password=body.password))


@router.delete("/users/{username}", status_code=status.HTTP_204_NO_CONTENT, responses=errors(401, 403, 404, 409, 422))
def delete_user(svc: ServicesDep, user: Admin, username: UserNamePath) -> None:
    svc.users.delete(username, by=user)
