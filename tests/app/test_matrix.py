"""Every route × every role (none, viewer, operator, admin), from the app's own route table so that a new
route fails here until its role is stated; after each request that changes something or tries to, its
audit row is there."""

from __future__ import annotations

import time
from collections.abc import Iterator

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute, iter_route_contexts

from app.main import create_app
from app.middleware import UNAUDITED
from app.settings import Settings
from tests.app.conftest import ADMIN_PASSWORD, Server, start_server, stop_server

ROLES = ("none", "viewer", "operator", "admin")
RANK = {role: i for i, role in enumerate(ROLES)}
PUBLIC = "none"
COOKIE = "cookie"  # the 3D view: signed in by the cookie of POST /api/view3d/session (tests/app/test_security.py)

# the least role each route needs
NEEDS: dict[tuple[str, str], str] = {
    ("GET", "/api/health"): PUBLIC,
    ("POST", "/api/auth/token"): PUBLIC,
    ("POST", "/api/auth/logout-all"): "viewer",
    ("GET", "/api/me"): "viewer",
    ("POST", "/api/ws-ticket"): "viewer",
    ("GET", "/api/status"): "viewer",
    ("GET", "/api/controllers"): "viewer",
    ("PUT", "/api/controller"): "operator",
    ("PATCH", "/api/controller/gains"): "operator",
    ("POST", "/api/runs"): "operator",
    ("GET", "/api/runs"): "viewer",
    ("GET", "/api/runs/compare"): "viewer",
    ("POST", "/api/trajectory/preview"): "viewer",
    ("GET", "/api/runs/{run_id}"): "viewer",
    ("GET", "/api/runs/{run_id}/telemetry"): "viewer",
    ("POST", "/api/runs/{run_id}/stop"): "operator",
    ("POST", "/api/estop"): "viewer",
    ("POST", "/api/reset"): "operator",
    ("POST", "/api/lower"): "operator",
    ("POST", "/api/move"): "operator",
    ("POST", "/api/sim/payload"): "operator",
    ("GET", "/api/presets"): "viewer",
    ("PUT", "/api/presets"): "operator",
    ("DELETE", "/api/presets/{preset_id}"): "operator",
    ("GET", "/api/audit"): "admin",
    ("GET", "/api/users"): "admin",
    ("POST", "/api/users"): "admin",
    ("PATCH", "/api/users/{username}"): "admin",
    ("DELETE", "/api/users/{username}"): "admin",
    ("POST", "/api/view3d/session"): "viewer",
    ("GET", "/view3d"): PUBLIC,  # a redirect to /view3d/
    ("GET", "/view3d/{path:path}"): COOKIE,
    ("WS", "/ws/telemetry"): "viewer",  # tests/app/test_server.py
    ("WS", "/view3d"): COOKIE,
    ("WS", "/ws/foxglove"): "viewer",  # tests/app/test_foxglove_live.py
    ("GET", "/metrics"): "admin",  # or the metrics token from loopback: tests/app/api/test_metrics.py
    ("POST", "/api/tuning"): "operator",
    ("GET", "/api/tuning"): "viewer",
    ("GET", "/api/tuning/cluster"): "viewer",
    ("POST", "/api/tuning/schedules"): "operator",
    ("GET", "/api/tuning/schedules"): "viewer",
    ("GET", "/api/tuning/schedules/{name}"): "viewer",
    ("GET", "/api/tuning/{job_id}"): "viewer",
    ("GET", "/api/tuning/{job_id}/responses"): "viewer",
    ("POST", "/api/tuning/{job_id}/cancel"): "operator",
    ("POST", "/api/tuning/{job_id}/resume"): "operator",
    ("POST", "/api/models"): "operator",  # tests/app/api/test_models.py
    ("GET", "/api/models"): "viewer",
    ("GET", "/api/models/{name}"): "viewer",
    ("GET", "/api/models/{name}/versions"): "viewer",
    ("POST", "/api/runs/{run_id}/replay"): "operator",
    ("GET", "/api/runs/{run_id}/twin"): "viewer",
}

STEPS = {"initial_angle_deg": 10.0, "steps": [{"time_s": 0.5, "angle_deg": 10.0}], "duration_s": 1.0}
PATHS = {
    "{run_id}": "1",
    "{preset_id}": "1",
    "{username}": "nobody",
    "{path:path}": "",
    "{job_id}": "1",
    "{name}": "matrix",
}
BODIES = {
    ("POST", "/api/auth/token"): {"data": {"username": "admin", "password": ADMIN_PASSWORD}},
    ("PUT", "/api/controller"): {"json": {"controller": "ff+fuzzy", "gains": {}}},
    ("PATCH", "/api/controller/gains"): {"json": {"gains": {"k_m": 0.5}}},
    ("POST", "/api/runs"): {"json": {"payload_kg": 10, "controller": "pid", "trajectory": {"kind": "steps", **STEPS}}},
    ("POST", "/api/trajectory/preview"): {"json": {"trajectory": {"kind": "lift-hold-return"}}},
    ("POST", "/api/lower"): {"json": {}},
    ("POST", "/api/move"): {"json": {"angle_deg": 10.0}},  # where the arm rests: refused (409), audited
    ("POST", "/api/sim/payload"): {"json": {"payload_kg": 0}},
    ("PUT", "/api/presets"): {"json": {"name": "matrix", "controller": "pid", "gains": {"k_p": 1.0}}},
    ("POST", "/api/users"): {"json": {"username": "matrix-{role}", "password": "a-long-password", "role": "viewer"}},
    ("PATCH", "/api/users/{username}"): {"json": {"role": "viewer"}},
    ("POST", "/api/tuning"): {
        "json": {"controller": "pid", "gains": [{"name": "k_p", "low": 4.0, "high": 5.0, "points": 2}]}
    },
    ("POST", "/api/tuning/schedules"): {
        "json": {"name": "matrix", "controller": "pid", "points": [{"payload_kg": 10.0, "gains": {"k_p": 4.0}}]}
    },
    ("POST", "/api/models"): {"json": {"name": "matrix", "runs": [1]}},
    ("POST", "/api/runs/{run_id}/replay"): {"json": {"controller": "pid", "model": {"name": "paper-sim"}}},
}
QUERIES = {("GET", "/api/runs/compare"): {"ids": "1"}}


def app_routes() -> set[tuple[str, str]]:
    app = create_app(Settings(database_url="sqlite://"))
    found = set()
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if isinstance(route, APIRoute):
            found |= {(method, context.path) for method in route.methods}
        elif isinstance(route, APIWebSocketRoute):
            found.add(("WS", context.path))
    return found - {("GET", "/openapi.json"), ("GET", "/docs"), ("GET", "/docs/oauth2-redirect"), ("GET", "/redoc")}


def test_every_route_of_the_app_has_its_role_stated():
    assert app_routes() == set(NEEDS)


@pytest.fixture(scope="module")
def matrix_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("matrix")
    srv = start_server(f"sqlite:///{folder / 'pamlab.db'}", folder / "serve.log", tuning_cluster=True)
    yield srv
    stop_server(srv)


def newest_audit_id(admin) -> int:  # type: ignore[no-untyped-def]
    rows = admin.get("/api/audit", params={"limit": 1}).json()
    return rows[0]["id"] if rows else 0


def test_role_route_matrix_and_an_audit_row_after_each_change(matrix_server: Server):
    admin = matrix_server.client(matrix_server.token())
    clients = {
        "none": matrix_server.client(),
        "viewer": matrix_server.client(matrix_server.add_user(admin, "mia-viewer", "viewer")),
        "operator": matrix_server.client(matrix_server.add_user(admin, "mia-operator", "operator")),
        "admin": admin,
    }
    actors = {"none": "-", "viewer": "mia-viewer", "operator": "mia-operator", "admin": "admin"}
    # reads the audit log: another admin, whose session outlives the admin's own sign-out everywhere
    auditor = matrix_server.client(matrix_server.add_user(admin, "mia-auditor", "admin"))
    checked = 0
    for (method, path), needs in sorted(NEEDS.items()):
        if method == "WS" or needs == COOKIE or path == "/view3d":
            continue
        url = path
        for placeholder, value in PATHS.items():
            url = url.replace(placeholder, value)
        for role in ROLES:
            kwargs = {k: _fill(v, role) for k, v in BODIES.get((method, path), {}).items()}
            before = newest_audit_id(auditor)
            answer = clients[role].request(method, url, params=QUERIES.get((method, path)), **kwargs)
            where = f"{role} {method} {path}: {answer.status_code} {answer.text[:200]}"
            if needs != PUBLIC and role == "none":
                assert answer.status_code == 401, where
            elif needs != PUBLIC and RANK[role] < RANK[needs]:
                assert answer.status_code == 403, where
            else:
                assert answer.status_code not in (401, 403) and answer.status_code < 500, where
            if method != "GET" and path not in UNAUDITED:
                row = _audit_row_after(auditor, before, estop=path == "/api/estop")
                assert row is not None, f"no audit row: {where}"
                assert row["actor"] == actors[role], (where, row)
            checked += 1
            if path == "/api/auth/logout-all" and role != "none":  # that user's sessions ended: sign in again
                password = ADMIN_PASSWORD if role == "admin" else f"{actors[role]}-password"
                clients[role].headers["Authorization"] = f"Bearer {matrix_server.token(actors[role], password)}"
        if path == "/api/estop":
            admin.post("/api/reset").raise_for_status()  # so that the commands after it are not all refused
    assert checked == 4 * sum(1 for (m, p), n in NEEDS.items() if m != "WS" and n != COOKIE and p != "/view3d")


def _fill(value: object, role: str) -> object:
    if isinstance(value, dict):
        return {k: _fill(v, role) for k, v in value.items()}
    return value.replace("{role}", role) if isinstance(value, str) else value


def _audit_row_after(admin, before: int, estop: bool) -> dict | None:  # type: ignore[no-untyped-def]
    # the e-stop's row is written off its request path: give it a moment; every other row is there already
    deadline = time.monotonic() + (5.0 if estop else 0.0)
    while True:
        rows = admin.get("/api/audit", params={"limit": 1}).json()
        if rows and rows[0]["id"] > before:
            return rows[0]
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.05)


def test_nothing_answers_with_data_without_sign_in_but_health_sign_in_and_the_panel(matrix_server: Server):
    anonymous = matrix_server.client()
    assert anonymous.get("/api/health").status_code == 200
    panel = anonymous.get("/")
    assert panel.status_code == 200  # the panel's static files
    assert panel.headers["x-content-type-options"] == "nosniff" and panel.headers["x-frame-options"] == "SAMEORIGIN"
    assert anonymous.get("/view3d/").status_code == 401
    assert anonymous.get("/api/nowhere").status_code == 404
    wrong_method = anonymous.delete("/api/status")
    assert wrong_method.status_code == 405 and wrong_method.headers["allow"] == "GET"
