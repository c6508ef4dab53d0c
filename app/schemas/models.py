"""Bodies of the twin's routes: stored plant models (POST/GET /api/models), a run's counterfactual replay
(POST /api/runs/{id}/replay) and its twin (GET /api/runs/{id}/twin). Shape and finiteness are checked
here; what needs the database or pamcore (a run that exists, a parameter name, a base preset) is checked
by app/services/models.py and app/services/replay.py, which answer 422 naming the field."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import BeforeValidator, Field

from app.schemas.common import MAX_ID, Out, _In
from app.schemas.gains import ControllerName, GainValues


def _whole_number(value: Any) -> Any:
    # JSON has one number type: 136.0 is the integer 136 to a JSON Schema, and to these fields
    return int(value) if isinstance(value, float) and value.is_integer() else value


WholeNumber = BeforeValidator(_whole_number)
RowId = Annotated[int, WholeNumber, Field(ge=1, le=MAX_ID)]
ModelName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.+-]+$")]
Version = Annotated[int, WholeNumber, Field(ge=1, le=2**31 - 1)]
QueryVersion = Annotated[int, Field(ge=1, le=2**31 - 1)]  # a query's text is parsed as an integer anyway
ParameterName = Annotated[str, Field(min_length=1, max_length=40)]
Bound = Annotated[float, Field(allow_inf_nan=False)]


class ModelCreate(_In):
    name: ModelName
    runs: list[RowId] = Field(min_length=1, max_length=10, description="recorded runs to fit")
    holdout_runs: list[RowId] = Field(
        default_factory=list, max_length=10, description="recorded runs the model is scored on, not fitted to"
    )
    base: str = Field("paper-sim", max_length=32, description="the plant preset the model starts from")
    parameters: list[ParameterName] | None = Field(
        None,
        max_length=20,
        description="names of pamcore/identify/parameters.py PARAMETERS; default the nine of docs/identification.md",
    )
    bounds: dict[ParameterName, Annotated[list[Bound], Field(min_length=2, max_length=2)]] = Field(
        default_factory=dict,
        max_length=20,
        description="[low, high] searched for a parameter, inside its own range (docs/identification.md)",
    )
    starts: Annotated[int, WholeNumber] = Field(
        2, ge=1, le=8, description="multi-start: the base and starts - 1 points around it"
    )
    seed: Annotated[int, WholeNumber] = Field(0, ge=0, le=2**31 - 1)


class ModelOut(Out):
    name: str
    version: int
    status: str  # queued running done failed
    error: str | None
    base: str
    runs: list[int]
    holdout_runs: list[int]
    requested: dict[str, Any]
    parameters: dict[str, float] | None
    intervals: dict[str, list[float] | None] | None
    identifiable: dict[str, bool] | None
    fit: dict[str, float | None] | None
    overrides: dict[str, Any] | None = Field(None, description="the model as a plant file on its base")
    evaluations: int | None
    elapsed_s: float | None
    ran_on: str | None = Field(None, description="where the fit ran: cluster (Dask) or process")
    created_by: str
    created_at: datetime
    started_at: datetime | None
    ended_at: datetime | None


class ModelList(Out):
    total: int
    models: list[ModelOut]


class ModelRef(_In):
    name: Annotated[str, Field(min_length=1, max_length=64)]
    version: Version | None = None


class ReplayIn(_In):
    controller: ControllerName
    gains: GainValues = Field(default_factory=dict)
    model: ModelRef = Field(description="a plant preset (paper-sim, rig-like) or a stored model")
    seed: Annotated[int, WholeNumber] | None = Field(
        None, ge=0, le=2**31 - 1, description="sensor noise; default: the source's own (a replay's), else 0"
    )
