"""schemathesis against a running `pamlab serve`, as a library: every operation of /openapi.json, valid and
invalid data, every check, for one signed-in user. Used by tests/app/test_fuzz.py (bounded for CI) and
bench/fuzz_api.py (the long run)."""

from __future__ import annotations

from collections import Counter
from contextlib import suppress
from dataclasses import dataclass, field
from typing import Any

import hypothesis
import hypothesis.errors
import schemathesis
from hypothesis import HealthCheck, Phase, given
from schemathesis import GenerationMode
from schemathesis.core.failures import FailureGroup

# Operations whose validity depends on more than a JSON Schema can say: a trajectory's motion limits and
# rising waypoint times, whether the supply holds the payload at the trajectory's top, the stored schedule
# a run names; a tuning job's ranges and size (app.tuning.spec). A schema-valid request may fairly be
# refused there with a 422, but for runs and previews only with one that names such a field
# (refused_only_where_the_schema_cannot_say). The twin's routes name recorded runs (that have ended, with
# samples) and stored models (with a fit), and a twin's version needs its model's name: app/services/
# models.py and replay.py answer 422 naming the field. The gains are the schema's (one map per controller), so
# PUT /api/controller, PATCH /api/controller/gains and PUT /api/presets have the check as it is.
STATEFUL_RULES = r"^/api/(runs|trajectory/preview|tuning|tuning/schedules|models|runs/\{run_id\}/(replay|twin))$"
VALID_ALSO_REFUSED_WITH = ["2xx", "3xx", "401", "403", "404", "409", "422", "429", "5xx"]
CHECKED_BY_THE_SCHEMA_ONLY = ("/api/runs", "/api/trajectory/preview")
CONTROLLERS = {"pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy", "cascade"}  # the bodies' union tags, in an error's loc


def _beyond_the_schema(error: dict[str, Any], path: str = "/api/runs") -> bool:
    loc = [part for part in error.get("loc", []) if part not in CONTROLLERS][1:]  # past "body" and the tag
    field = loc[0] if loc else None
    if path == "/api/trajectory/preview" and (
        field == "gains" or (field == "payload_kg" and "needs its payload" in error.get("msg", ""))
    ):
        # the preview's prediction takes any controller's gains in one map (its schema cannot say whose)
        # and needs the run's payload with a controller (app/services/preview.py)
        return True
    return field in ("trajectory", "schedule") or (field == "payload_kg" and "supply can hold" in error.get("msg", ""))


def refused_only_where_the_schema_cannot_say(
    _ctx: object, response: schemathesis.Response, case: schemathesis.Case
) -> None:
    """A schema-valid run or preview refused with 422 names a field whose validity the schema cannot say."""
    if case.meta is None or not case.meta.generation.mode.is_positive or response.status_code != 422:
        return
    if case.operation.path not in CHECKED_BY_THE_SCHEMA_ONLY:
        return
    errors = response.json().get("detail", [])
    path = case.operation.path
    wrong = [e for e in errors if not _beyond_the_schema(e, path)] if isinstance(errors, list) else [errors]
    if wrong:
        raise AssertionError(f"valid data refused with 422 for what the schema says is valid: {wrong[:3]}")


@dataclass
class Tally:
    cases: int = 0
    by_status: Counter[int] = field(default_factory=Counter)
    failures: list[str] = field(default_factory=list)
    ended_early: bool = False  # linked sequences only: see fuzz_stateful

    @property
    def server_errors(self) -> int:
        return sum(n for code, n in self.by_status.items() if code >= 500)

    def summary(self) -> str:
        statuses = ", ".join(f"{code}: {n}" for code, n in sorted(self.by_status.items()))
        early = " (linked sequences ended early)" if self.ended_early else ""
        checks = f"{len(self.failures)} check failures{early}"
        return f"{self.cases} cases ({statuses}); {self.server_errors} × 5xx; {checks}"


def load_schema(base_url: str) -> schemathesis.BaseSchema:
    config = schemathesis.Config.from_dict(
        {
            "operations": [
                {
                    "include-path-regex": STATEFUL_RULES,
                    "checks": {"positive_data_acceptance": {"expected-statuses": VALID_ALSO_REFUSED_WITH}},
                },
                # it ends the fuzzing user's own sessions, and every case after it would be a 401
                # (tests/app/services/test_users.py and tests/app/test_security.py test it)
                {"include-path": "/api/auth/logout-all", "enabled": False},
            ]
        }
    )
    return schemathesis.openapi.from_url(f"{base_url}/openapi.json", config=config)


def fuzz(
    base_url: str,
    token: str,
    examples_per_operation: int,
    seed: int | None = None,
    cases: list[schemathesis.Case] | None = None,
) -> Tally:
    """Every operation, valid then invalid data, `examples_per_operation` cases each at most; all checks.
    The same cases every time unless a seed is given. Without a seed, an empty `cases` list is filled with
    them as they are drawn, and a filled one is sent again as it is, without drawing: the draws depend on
    neither the user nor the answers (1933 cases drawn twice, as two users: identical), and drawing them
    is about half of a user's minute on 2 cores."""
    headers = {"Authorization": f"Bearer {token}"}
    tally = Tally()
    if cases and seed is None:
        for case in cases:
            _send(case, base_url, headers, tally)
        return tally
    schema = load_schema(base_url)
    drawn: list[schemathesis.Case] = []
    for result in schema.get_all_operations():
        operation = result.ok()
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):

            @given(case=operation.as_strategy(generation_mode=mode))
            @hypothesis.settings(
                max_examples=examples_per_operation,
                deadline=None,
                database=None,
                derandomize=seed is None,
                phases=[Phase.explicit, Phase.generate],  # each failure is reported as found, not shrunk
                suppress_health_check=list(HealthCheck),
            )
            @hypothesis.seed(seed or 0)
            def one(case: schemathesis.Case) -> None:
                drawn.append(case)
                _send(case, base_url, headers, tally)

            # Unsatisfiable: nothing in this operation can be made invalid (it takes no input)
            with suppress(hypothesis.errors.Unsatisfiable):
                one()
    if cases is not None and seed is None:
        cases.extend(drawn)  # only a whole draw: after a failure midway the next user draws again
    return tally


def _send(case: schemathesis.Case, base_url: str, headers: dict[str, str], tally: Tally) -> None:
    response = case.call(base_url=base_url, headers=headers, timeout=30)
    tally.cases += 1
    tally.by_status[response.status_code] += 1
    try:
        case.validate_response(response, headers=headers, additional_checks=[refused_only_where_the_schema_cannot_say])
    except FailureGroup as exc:
        tally.failures.append(f"{case.operation.label}: {exc}"[:3000])


def fuzz_stateful(base_url: str, token: str, scenarios: int, steps: int = 10) -> Tally:
    """Sequences of calls along the links schemathesis finds between operations (create, then read, update,
    delete what was created), with the checks that need them (use after free, resource availability)."""
    schema = load_schema(base_url)
    headers = {"Authorization": f"Bearer {token}"}
    tally = Tally()

    class SignedIn(schema.as_state_machine()):  # type: ignore[misc]
        def get_call_kwargs(self, case: schemathesis.Case) -> dict[str, object]:
            return {"base_url": base_url, "headers": headers, "timeout": 30}

        def after_call(self, response: schemathesis.Response, case: schemathesis.Case) -> None:
            super().after_call(response, case)
            tally.cases += 1
            tally.by_status[response.status_code] += 1

        def validate_response(self, response: schemathesis.Response, case: schemathesis.Case, **kwargs: object) -> None:
            try:
                super().validate_response(response, case, **kwargs)
            except FailureGroup as exc:
                tally.failures.append(f"{case.operation.label} (stateful): {exc}"[:3000])

    try:
        SignedIn.run(settings=_stateful_settings(scenarios, steps))
    except hypothesis.errors.FlakyStrategyDefinition:
        # the rules open to a step depend on what the server answered before, which a replay cannot repeat
        tally.ended_early = True
    return tally


def _stateful_settings(scenarios: int, steps: int) -> hypothesis.settings:
    return hypothesis.settings(
        max_examples=scenarios,
        stateful_step_count=steps,
        deadline=None,
        database=None,
        derandomize=True,
        phases=[Phase.explicit, Phase.generate],
        suppress_health_check=list(HealthCheck),
    )
