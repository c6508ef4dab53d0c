"""The twin's routes (issue 21): stored plant models, a run's counterfactual replay and its twin. Each:
schema in, one service call, schema out. Operators create, viewers read; the services (built with the
others in app/wiring.py) audit."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Path, Query, status

from app.api.deps import Operator, ServicesDep, Viewer
from app.schemas.api import RunOut
from app.schemas.common import MAX_ID, errors
from app.schemas.models import ModelCreate, ModelList, ModelName, ModelOut, QueryVersion, ReplayIn

router = APIRouter(prefix="/api", tags=["models"])
RunIdPath = Annotated[int, Path(ge=1, le=MAX_ID)]
NamePath = Annotated[str, Path(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.+-]+$")]
READ = errors(401, 422)
READ_ONE = errors(401, 404, 422)
CHANGE = errors(401, 403, 404, 409, 413, 422)


@router.post("/models", status_code=status.HTTP_202_ACCEPTED, responses=CHANGE)
def create_model(svc: ServicesDep, user: Operator, body: ModelCreate) -> ModelOut:
    """Start an identification job: the model's next version, queued."""
    return ModelOut(**svc.models.create(user, body))


@router.get("/models", responses=READ)
def list_models(svc: ServicesDep, _user: Viewer) -> ModelList:
    """Each model's newest version."""
    return ModelList(**svc.models.newest())


@router.get("/models/{name}", responses=READ_ONE)
def get_model(
    svc: ServicesDep, _user: Viewer, name: NamePath, version: Annotated[QueryVersion | None, Query()] = None
) -> ModelOut:
    return ModelOut(**svc.models.get(name, version))


@router.get("/models/{name}/versions", responses=READ_ONE)
def model_versions(svc: ServicesDep, _user: Viewer, name: NamePath) -> list[ModelOut]:
    return [ModelOut(**r) for r in svc.models.versions(name)]


@router.post("/runs/{run_id}/replay", status_code=status.HTTP_201_CREATED, responses=CHANGE)
def replay_run(svc: ServicesDep, user: Operator, run_id: RunIdPath, body: ReplayIn) -> RunOut:
    """The run's trajectory and payload changes on a model, under these gains: a new, simulated run."""
    return RunOut(**svc.replays.replay(user, run_id, body))


@router.get("/runs/{run_id}/twin", responses=errors(401, 404, 409, 422))
def run_twin(
    svc: ServicesDep,
    _user: Viewer,
    run_id: RunIdPath,
    model: Annotated[ModelName | None, Query(description="a preset or a stored model; default the newest fit")] = None,
    version: Annotated[QueryVersion | None, Query()] = None,
    loop: Annotated[
        Literal["open", "closed"], Query(description="open: the recorded commands; closed: its controller")
    ] = "open",
    every: Annotated[int, Query(ge=1, le=1000)] = 10,
) -> dict[str, object]:
    return svc.replays.twin(run_id, model, version, loop, every)
