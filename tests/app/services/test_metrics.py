"""Who may read GET /metrics (app/services/metrics.py::check_access), and the trips' causes."""

from __future__ import annotations

import pytest

from app.auth import Principal
from app.db.engine import make_engine, migrate, session_factory
from app.services.metrics import RUN_STATUSES, Refused, ServiceMetrics, check_access, trip_cause

TOKEN = "a-metrics-token-of-some-length"
USERS = {"admin-jwt": Principal("ada", "admin"), "operator-jwt": Principal("otto", "operator")}


def principal(credential: str) -> Principal:
    if credential not in USERS:
        raise Refused(401, "invalid or expired token")
    return USERS[credential]


def refused(authorization: str, host: str | None, token: str | None = TOKEN) -> int:
    with pytest.raises(Refused) as refusal:
        check_access(authorization, host, token, principal)
    return refusal.value.status_code


@pytest.mark.parametrize("host", ["127.0.0.1", "127.8.9.1", "::1", "::ffff:127.0.0.1"])
def test_the_metrics_token_is_taken_from_loopback(host: str):
    assert check_access(f"Bearer {TOKEN}", host, TOKEN, principal) == "metrics token"


@pytest.mark.parametrize("host", ["192.168.1.20", "10.0.0.1", "::ffff:10.0.0.1", "2001:db8::1", None, "testclient"])
def test_the_metrics_token_from_elsewhere_is_refused(host: str | None):
    assert refused(f"Bearer {TOKEN}", host) == 403


def test_an_admin_reads_from_anywhere_and_nobody_else_does():
    assert check_access("Bearer admin-jwt", "192.168.1.20", TOKEN, principal) == "ada"
    assert check_access("bearer admin-jwt", "192.168.1.20", None, principal) == "ada"
    assert refused("Bearer operator-jwt", "127.0.0.1") == 403
    assert refused("", "127.0.0.1") == 401
    assert refused("Basic YWRtaW46eA==", "127.0.0.1") == 401
    assert refused("Bearer ", "127.0.0.1") == 401
    assert refused(f"Bearer {TOKEN}x", "127.0.0.1") == 401  # not the token: read as a bearer token, unknown
    assert refused(f"Bearer {TOKEN}", "127.0.0.1", token=None) == 401  # no metrics token configured


@pytest.mark.parametrize(
    ("reason", "actor", "cause"),
    [
        ("e-stop by ada", "ada", "estop"),
        ("web process heartbeat lost (1.02 s)", "supervisor", "heartbeat"),
        ("web process gone", "supervisor", "heartbeat"),
        ("25 loop overruns in a row", "supervisor", "overruns"),
        ("over-speed: 95 deg/s above 90 deg/s", "supervisor", "over_speed"),
        ("following error 41.0 deg above 40 deg for 2.00 s", "supervisor", "following_error"),
        ("sensor stale: 10 reads in a row without a fresh sample", "control", "sensor_stale"),
        ("non-finite controller output", "supervisor", "controller_output"),
        ("restarted after the control process died: reset, then lower or start", "control", "restart"),
        ("the service started on a rig: check the arm, then reset", "control", "restart"),
        ("stopped by otto", "otto", "operator"),
        ("something new", "control", "other"),
    ],
)
def test_a_trip_reason_has_one_of_a_few_causes(reason: str, actor: str, cause: str):
    assert trip_cause(reason, actor) == cause


def _runs_families(sessions: object) -> dict[str, list]:
    # only the database part: the other parts of the collector are not touched by _runs
    metrics = ServiceMetrics.__new__(ServiceMetrics)
    metrics._sessions = sessions  # type: ignore[assignment]
    return {family.name: family.samples for family in metrics._runs()}


def test_runs_by_status_and_a_scrape_that_outlives_the_database(tmp_path):
    url = f"sqlite:///{tmp_path / 'pamlab.db'}"
    migrate(url)
    engine = make_engine(url)
    families = _runs_families(session_factory(engine))
    assert families["pamlab_database_up"][0].value == 1.0
    assert {s.labels["status"]: s.value for s in families["pamlab_runs"]} == dict.fromkeys(RUN_STATUSES, 0)
    engine.dispose()
    gone = make_engine(f"sqlite:///{tmp_path / 'no-such-folder' / 'pamlab.db'}")  # cannot be opened
    families = _runs_families(session_factory(gone))
    assert families["pamlab_database_up"][0].value == 0.0
    assert families["pamlab_runs"] == []
    gone.dispose()
