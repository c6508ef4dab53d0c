"""Bad input against a real `pamlab serve`: lone surrogates (422, audited, the connection kept), unknown query
parameters (422), audit filters, and gains as the OpenAPI publishes them (one map per controller, bounded)."""

from __future__ import annotations

import http.client
import json
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from urllib.parse import urlencode, urlsplit

import pytest

from app.schemas.gains import CONTROLLER_GAINS, CONTROLLER_NAMES, GainsPatch
from pamcore.controllers.registry import gains_schema
from tests.app.conftest import Server, start_server, stop_server

SECURITY_HEADERS = ("x-content-type-options", "referrer-policy", "x-frame-options", "cache-control")


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("bad-input")
    server = start_server(f"sqlite:///{folder / 'pamlab.db'}", folder / "serve.log")
    admin = server.client(server.token())
    server.add_user(admin, "otto", "operator")
    server.add_user(admin, "vera", "viewer")
    yield server
    stop_server(server)


class Connection:
    """One keep-alive HTTP/1.1 connection: each request on the same socket, or an error."""

    def __init__(self, server: Server, token: str) -> None:
        address = urlsplit(server.url)
        self.http = http.client.HTTPConnection(address.hostname or "127.0.0.1", address.port, timeout=10)
        self.auth = {"Authorization": f"Bearer {token}"}
        self.socket: object = None

    def send(self, method: str, path: str, body: bytes | None = None) -> tuple[int, dict[str, str], bytes]:
        headers = {**self.auth, **({"Content-Type": "application/json"} if body is not None else {})}
        self.http.request(method, path, body=body, headers=headers)
        response = self.http.getresponse()
        content = response.read()
        if self.socket is None:
            self.socket = self.http.sock
        assert self.http.sock is self.socket, "the server closed the connection: this request needed a new one"
        return response.status, {k.lower(): v for k, v in response.getheaders()}, content

    def close(self) -> None:
        self.http.close()


def _audit(srv: Server, **filters: str) -> list[dict]:
    admin = srv.client(srv.token())
    answer = admin.get("/api/audit", params={"limit": 1000, **filters})
    assert answer.status_code == 200, answer.text
    return answer.json()


def test_a_lone_surrogate_is_refused_audited_and_the_connection_kept(srv: Server):
    connection = Connection(srv, srv.token("otto", "otto-password"))
    since = datetime.now(UTC).isoformat()
    cases = [  # each as a JSON escape; the last as the raw bytes Python's decoder passes through
        ("POST", "/api/trajectory/preview", rb'{"trajectory": "\udc00"}', ["body", "trajectory"]),
        ("PATCH", "/api/controller/gains", rb'{"gains": {"k_p": "\udc00"}}', ["body", "gains", "k_p"]),
        ("PATCH", "/api/controller/gains", rb'{"gains": {"\ud800": 1}}', ["body", "gains", "\\ud800"]),
        ("PUT", "/api/presets", rb'{"name": "a\udc00", "controller": "pid", "gains": {}}', ["body", "name"]),
        ("PUT", "/api/presets", b'{"name": "a\xed\xb0\x80", "controller": "pid", "gains": {}}', ["body", "name"]),
    ]
    try:
        for method, path, body, loc in cases:
            status, headers, content = connection.send(method, path, body)
            assert status == 422, (path, content)
            error = json.loads(content)["detail"][0]
            assert error["loc"] == loc and "surrogate" in error["msg"]
            assert all(name in headers for name in SECURITY_HEADERS), headers
            status, _, _ = connection.send("GET", "/api/me")  # the same connection serves the next request
            assert status == 200
        # a pair of surrogates is one character: taken, on the same connection
        status, _, content = connection.send("PUT", "/api/presets", rb'{"name": "x", "controller": "pid", "gains": {}}')
        assert status == 201, content
        status, _, content = connection.send("POST", "/api/trajectory/preview", rb'{"trajectory": "\ud83d\ude00"}')
        assert status == 422 and b"surrogate" not in content  # not a trajectory, but a character
    finally:
        connection.close()
    refused = [a for a in _audit(srv, since=since, outcome="invalid") if a["detail"] == "HTTP 422"]
    paths = sorted(a["request"]["path"] for a in refused)
    # the preview changes nothing and is not audited (README, Audit); the four attempts at a change are
    assert paths == ["/api/controller/gains"] * 2 + ["/api/presets"] * 2


def test_an_unknown_query_parameter_is_refused(srv: Server):
    viewer = srv.client(srv.token("vera", "vera-password"))
    admin = srv.client(srv.token())
    for client, path, params in [
        (viewer, "/api/runs", {"stauts": "failed"}),  # a misspelt filter would answer every run
        (viewer, "/api/runs", {"status": "failed", "from": "2026-01-01T00:00:00Z"}),
        (admin, "/api/audit", {"user": "otto"}),
        (viewer, "/api/presets", {"name": "x"}),
        (viewer, "/api/tuning", {"state": "running"}),
        (viewer, "/api/tuning/schedules", {"controller": "pid"}),
        (viewer, "/api/runs/1/telemetry", {"fmt": "csv"}),
        (admin, "/api/users", {"role": "admin"}),
    ]:
        answer = client.get(path, params=params)
        assert answer.status_code == 422, (path, answer.text)
        unknown = sorted(set(params) - {"status"})
        assert [e["loc"] for e in answer.json()["detail"]] == [["query", name] for name in unknown]
        assert all("not a parameter of this route" in e["msg"] for e in answer.json()["detail"])
    assert viewer.get("/api/runs", params={"status": "failed", "limit": 5}).status_code == 200
    assert admin.get("/api/audit", params={"actor": "otto", "limit": 5}).status_code == 200
    # every GET says so in its OpenAPI entry
    spec = viewer.get("/openapi.json").json()
    gets = {path: ops["get"] for path, ops in spec["paths"].items() if "get" in ops and path.startswith("/api/")}
    assert gets and all("422" in op["responses"] for op in gets.values()), [
        path for path, op in gets.items() if "422" not in op["responses"]
    ]


def test_the_audit_log_filters_by_time_actor_action_and_outcome(srv: Server):
    operator = srv.client(srv.token("otto", "otto-password"))
    before = datetime.now(UTC)
    assert operator.patch("/api/controller/gains", json={"gains": {"k_m": 0.7}}).status_code == 200
    assert operator.put("/api/presets", json={"name": "audit-a", "controller": "ff", "gains": {}}).status_code == 201
    after = datetime.now(UTC)
    late = (after + timedelta(seconds=1)).isoformat()
    rows = _audit(srv, since=before.isoformat(), until=after.isoformat(), actor="otto")
    assert {(a["action"], a["outcome"]) for a in rows} == {("set_gains", "applied"), ("save_preset", "applied")}
    assert all(before <= datetime.fromisoformat(a["at"]) <= after for a in rows)
    only = _audit(srv, since=before.isoformat(), action="set_gains", outcome="applied", actor="otto")
    assert [a["action"] for a in only] == ["set_gains"]
    assert _audit(srv, since=late) == []
    assert _audit(srv, since=before.isoformat(), actor="nobody") == []
    assert _audit(srv, since=before.isoformat(), actor="otto", outcome="refused") == []
    admin = srv.client(srv.token())
    for params in [{"outcome": "maybe"}, {"since": "yesterday"}, {"until": "2026-12-12T02:26:09"}, {"actor": ""}]:
        assert admin.get("/api/audit", params=params).status_code == 422, params


def test_gains_are_published_per_controller_with_bounds_and_nothing_else(srv: Server):
    spec = srv.client().get("/openapi.json").json()
    schemas = spec["components"]["schemas"]
    for path, method in [("/api/runs", "post"), ("/api/presets", "put"), ("/api/controller", "put")]:
        body = spec["paths"][path][method]["requestBody"]["content"]["application/json"]["schema"]
        assert body["discriminator"]["propertyName"] == "controller"
        assert sorted(body["discriminator"]["mapping"]) == sorted(CONTROLLER_NAMES)
        for controller, ref in body["discriminator"]["mapping"].items():
            member = schemas[ref.rsplit("/", 1)[1]]
            assert member["properties"]["controller"]["const"] == controller
            assert member["additionalProperties"] is False
            gains = schemas[member["properties"]["gains"]["$ref"].rsplit("/", 1)[1]]
            _assert_gains_schema(gains, controller)
    patch = schemas["GainsPatch"]["properties"]["gains"]
    assert patch["minProperties"] == 1 and "oneOf" not in patch  # k_p is a gain of pid and of ff+pid
    members = [schemas[m["$ref"].rsplit("/", 1)[1]] for m in patch["anyOf"]]
    for controller, gains in zip(CONTROLLER_NAMES, members, strict=True):
        _assert_gains_schema(gains, controller)


def _assert_gains_schema(gains: dict, controller: str) -> None:
    defined = gains_schema()[controller]
    assert gains["additionalProperties"] is False and sorted(gains["properties"]) == sorted(defined)
    for name, info in defined.items():
        prop = gains["properties"][name]
        number = prop["anyOf"][0] if info["off_at_inf"] else prop
        assert (number["type"], number["minimum"], number["maximum"]) == ("number", info["min"], info["max"])
        assert info["off_at_inf"] == ({"type": "null"} in prop.get("anyOf", []))


def test_a_gain_name_has_the_same_bounds_in_every_controller():
    # PATCH checks a map against the first controller that has all its gains: that equals "any of them"
    # (as published) only while a gain shared by controllers has the same bounds in each
    seen: dict[str, tuple[float, float, bool]] = {}
    for controller in CONTROLLER_NAMES:
        for name, info in gains_schema()[controller].items():
            bounds = (info["min"], info["max"], info["off_at_inf"])
            assert seen.setdefault(name, bounds) == bounds, (controller, name)
    assert set(CONTROLLER_GAINS) == set(CONTROLLER_NAMES)
    for gains, error in [({"k_p": 1.0, "g1": 0.5}, "no controller has all"), ({"max_union": 0.5}, "switch")]:
        with pytest.raises(ValueError, match=error):
            GainsPatch.model_validate({"gains": gains})
    assert GainsPatch.model_validate({"gains": {"integral_limit_v": None}}).gains == {"integral_limit_v": None}


def test_valid_gains_are_taken_as_before_and_invalid_ones_refused_at_the_door(srv: Server):
    operator = srv.client(srv.token("otto", "otto-password"))
    status = operator.get("/api/status").json()
    assert status["state"] == "IDLE", status
    # the contract for a client that sends valid gains is unchanged
    assert operator.put("/api/controller", json={"controller": "pid", "gains": {"k_p": 1.5}}).status_code == 200
    applied = operator.patch("/api/controller/gains", json={"gains": {"k_i": 2, "integral_limit_v": None}})
    assert applied.status_code == 200 and applied.json()["applied"]["gains"]["k_i"] == 2.0
    assert applied.json()["applied"]["gains"]["integral_limit_v"] is None
    saved = operator.put("/api/presets", json={"name": "pid-soft", "controller": "pid", "gains": {"k_p": 1.0}})
    assert saved.status_code == 201 and saved.json()["gains"] == {"k_p": 1.0}
    for body, loc in [
        ({"name": "bad", "controller": "pid", "gains": {"g1": 0.4}}, ["body", "pid", "gains", "g1"]),
        ({"name": "bad", "controller": "fuzzy", "gains": {"h": 9}}, ["body", "fuzzy", "gains", "h"]),
        ({"name": "bad", "controller": "pid", "gains": {"derivative_on_measurement": 0.5}}, None),
    ]:
        answer = operator.put("/api/presets", json=body)
        assert answer.status_code == 422, answer.text
        assert loc is None or answer.json()["detail"][0]["loc"] == loc
    # gains of another controller than the active one: valid, refused in this state, and nothing changes
    other = operator.patch("/api/controller/gains", json={"gains": {"g1": 0.5}})
    assert other.status_code == 409 and "not a gain of pid" in other.text
    mixed = operator.patch("/api/controller/gains", json={"gains": {"k_p": 1.0, "g1": 0.5}})
    assert mixed.status_code == 422 and mixed.json()["detail"][0]["loc"] == ["body", "gains"]
    after = operator.get("/api/status").json()
    assert after["controller"] == "pid" and after["gains"]["k_p"] == 1.5 and after["seq"] == applied.json()["seq"]
    log = Path(srv.log).read_text()
    assert "Traceback" not in log, log[-3000:]


def test_an_unknown_query_parameter_names_the_ones_the_route_takes(srv: Server):
    viewer = srv.client(srv.token("vera", "vera-password"))
    answer = viewer.get("/api/runs?" + urlencode({"limt": 5}))
    message = answer.json()["detail"][0]["msg"]
    for name in ("controller", "status", "since", "until", "limit", "offset"):
        assert name in message
