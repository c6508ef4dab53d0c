"""What every request and answer body of the API shares: ids, times in RFC 3339, the error answers, and
the strict base of every request body."""

from __future__ import annotations

import re
from datetime import UTC, datetime
from typing import Annotated, Any

from pydantic import AfterValidator, AwareDatetime, BaseModel, BeforeValidator, ConfigDict, Field, field_validator

# ids are INTEGER columns: 32 bits in PostgreSQL, so nothing larger may reach a query
MAX_ID = 2**31 - 1
MAX_OFFSET = 10**9
RowId = Annotated[int, Field(ge=1, le=MAX_ID)]
Offset = Annotated[int, Field(ge=0, le=MAX_OFFSET)]
UserName = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.-]+$")]


class Out(BaseModel):
    """An answer's body. Its times say they are UTC (they end in Z): SQLite hands back naive datetimes, and
    every time the service stores is UTC. The one place that says so, for every answer's model."""

    @field_validator("*", mode="after")
    @classmethod
    def _utc(cls, value: Any) -> Any:
        if isinstance(value, datetime):
            return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
        return value


_RFC3339 = re.compile(r"^(\d{4})-(\d{2})-(\d{2})[Tt ](\d{2}):(\d{2}):(\d{2})(\.\d+)?([Zz]|[+-]\d{2}:\d{2})$")
# the range of what a query may mean; an instant outside it is taken as the nearest end, which selects the same
EARLIEST = datetime(1970, 1, 1, tzinfo=UTC)
LATEST = datetime(9000, 1, 1, tzinfo=UTC)


def _rfc3339(value: object) -> datetime:
    # pydantic alone would also take a number as UNIX time, or a date-time without its offset: a query must
    # say which instant it means
    match = _RFC3339.match(value) if isinstance(value, str) else None
    if match is None:
        raise ValueError("must be an RFC 3339 date-time with its offset, e.g. 2026-12-12T02:26:09Z")
    text = match.string.upper().replace("Z", "+00:00").replace(" ", "T")
    if match.group(6) == "60":  # a leap second reads as the second before it
        text = text[:17] + "59" + text[19:]
    try:
        parsed = datetime.fromisoformat(text)
    except ValueError as exc:
        raise ValueError(f"not a date-time: {exc}") from None
    try:
        return min(max(parsed, EARLIEST), LATEST).astimezone(UTC)
    except OverflowError:  # year 1 or 9999 shifted by its offset past what datetime holds
        return EARLIEST if parsed.year < 5000 else LATEST


QueryDatetime = Annotated[AwareDatetime, BeforeValidator(_rfc3339)]


def _run_ids(text: str) -> list[int]:
    ids = [int(i) for i in text.split(",")]
    if any(not 1 <= i <= MAX_ID for i in ids):
        raise ValueError(f"each run id lies in 1..{MAX_ID}")
    return ids


RunIds = Annotated[
    str,
    Field(pattern=r"^[1-9][0-9]{0,8}(,[1-9][0-9]{0,8}){0,19}$", description="comma-separated run ids, up to 20"),
    AfterValidator(_run_ids),
]


class ErrorOut(Out):
    detail: str


class FieldError(Out):
    loc: list[str | int]
    msg: str
    type: str
    input: Any = None


class ValidationErrorOut(Out):
    detail: list[FieldError]


_ERRORS: dict[int, tuple[type[BaseModel], str]] = {
    401: (ErrorOut, "No valid bearer token (or a wrong user name or password)"),
    403: (ErrorOut, "The signed-in user's role does not allow this"),
    404: (ErrorOut, "No such resource"),
    409: (ErrorOut, "Valid, but refused in the current state"),
    413: (ErrorOut, "Request body over the size limit"),
    422: (ValidationErrorOut, "Invalid input: each error names its field and the reason"),
    429: (ErrorOut, "Too many failed sign-ins from this address for this user; see Retry-After"),
    503: (ErrorOut, "The control process is not available"),
}


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI entries of the error statuses a route may answer, with their body's schema."""
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        model, description = _ERRORS[code]
        entry: dict[str, Any] = {"model": model, "description": description}
        if code == 429:
            entry["headers"] = {"Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}}
        if code == 401:
            entry["headers"] = {"WWW-Authenticate": {"description": "Bearer", "schema": {"type": "string"}}}
        out[code] = entry
    return out


class _In(BaseModel):
    # strict: a JSON boolean or string is not taken for a number
    model_config = ConfigDict(extra="forbid", strict=True)
