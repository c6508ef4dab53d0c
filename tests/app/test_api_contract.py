"""What every answer carries: the security headers (500s included, on a connection that stays open),
no-store on the API, times in UTC with their offset, and /docs served from this service under a CSP."""

from __future__ import annotations

import base64
import hashlib
import http.client
import re
import threading
import time
import types
import typing
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

import httpx
import pytest
import uvicorn
from fastapi import FastAPI
from fastapi.routing import APIRoute, iter_route_contexts
from pydantic import BaseModel

from app.db.engine import make_engine, migrate, session_factory
from app.main import STATIC, create_app
from app.middleware import API_CSP, PAGE_CSP
from app.pages import SWAGGER_UI
from app.schemas.common import Out
from app.schemas.tuning import JobOut, ScheduleOut
from app.services.audit import AuditLog, AuditQuery, audit_log
from app.settings import Settings
from tests.app.conftest import Server, free_port, start_server, stop_server

TOO_LONG_S = 120.0


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("contract")
    server = start_server(f"sqlite:///{folder / 'pamlab.db'}", folder / "serve.log", env={"PAMLAB_DASK_WORKERS": "1"})
    admin = server.client(server.token())
    server.add_user(admin, "otto", "operator")
    yield server
    stop_server(server)


def test_every_api_answer_says_no_store(srv: Server):
    token = httpx.post(f"{srv.url}/api/auth/token", data={"username": "admin", "password": "admin-secret-1"})
    assert token.status_code == 200 and token.headers["cache-control"] == "no-store"  # RFC 6749 5.1
    admin = srv.client(token.json()["access_token"])
    answers = [
        admin.get("/api/status"),
        admin.get("/api/runs/999"),  # 404
        admin.get("/api/runs", params={"limit": 0}),  # 422
        srv.client().get("/api/runs"),  # 401
        httpx.post(f"{srv.url}/api/auth/token", data={"username": "admin", "password": "wrong"}),
        admin.post("/api/presets", content=b"x" * 200_000),  # 413, refused before the app reads it
        httpx.get(f"{srv.url}/api/health"),
    ]
    for answer in answers:
        assert answer.headers.get("cache-control") == "no-store", (answer.request.url, answer.status_code)
        assert answer.headers["content-security-policy"] == API_CSP
    panel = httpx.get(f"{srv.url}/")
    assert panel.status_code == 200 and "cache-control" not in panel.headers  # static files may be cached
    assert panel.headers["content-security-policy"] == PAGE_CSP


def test_times_in_answers_end_in_z(srv: Server):
    operator = srv.client(srv.token("otto", "otto-password"))
    spec = {"kind": "grid", "controller": "fuzzy", "gains": [{"name": "g1", "low": 0.3, "high": 0.5, "points": 2}]}
    submitted = operator.post("/api/tuning", json=spec)
    assert submitted.status_code == 201, submitted.text
    assert submitted.json()["created_at"].endswith("Z")
    job_id = submitted.json()["id"]
    deadline = time.monotonic() + TOO_LONG_S
    job = submitted.json()
    while job["status"] in ("queued", "running") and time.monotonic() < deadline:
        time.sleep(0.5)
        job = operator.get(f"/api/tuning/{job_id}").json()
    assert job["status"] == "completed", job
    for name in ("created_at", "started_at", "ended_at"):
        assert job[name].endswith("Z"), (name, job[name])
    listed = operator.get("/api/tuning").json()["jobs"]
    assert all(j["created_at"].endswith("Z") and j["ended_at"].endswith("Z") for j in listed)
    users = srv.client(srv.token()).get("/api/users").json()
    assert all(u["created_at"].endswith("Z") for u in users)


def test_schedules_and_jobs_answer_utc_from_a_naive_time():
    naive = datetime(2026, 12, 18, 9, 30, 5, 120000)  # as SQLite hands it back
    schedule = ScheduleOut.model_validate(
        {
            "id": 1,
            "name": "s",
            "version": 1,
            "controller": "fuzzy",
            "payloads_kg": [0.0],
            "gains": [{}],
            "slew_s": 1.0,
            "source_job_id": None,
            "created_by": "otto",
            "created_at": naive,
        }
    )
    assert schedule.model_dump_json().count('"2026-12-18T09:30:05.120000Z"') == 1
    progress = {"points_done": 0, "points_total": 1, "rate_points_s": None, "eta_s": None, "elapsed_s": None}
    job = JobOut.model_validate(
        {
            "id": 1,
            "status": "completed",
            "status_reason": None,
            "kind": "grid",
            "controller": "pid",
            "operator": "otto",
            "created_at": naive,
            "started_at": naive,
            "ended_at": naive,
            "spec": {},
            "progress": progress,
        }
    )
    assert job.model_dump_json().count("09:30:05.120000Z") == 3


def _mentions_datetime(annotation: object) -> bool:
    return annotation is datetime or any(_mentions_datetime(a) for a in typing.get_args(annotation))


def _models(annotation: object) -> Iterator[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        yield annotation
        for field in annotation.model_fields.values():
            yield from _models(field.annotation)
    for arg in typing.get_args(annotation):
        yield from _models(arg)


def test_every_answer_model_with_a_time_makes_it_utc():
    app = create_app(Settings(viser_port=0))
    answers: set[type[BaseModel]] = set()
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if isinstance(route, APIRoute):
            answers.update(_models(route.response_model))
            for extra in route.responses.values():
                answers.update(_models(extra.get("model")))
    timed = {m for m in answers if any(_mentions_datetime(f.annotation) for f in m.model_fields.values())}
    assert {"RunOut", "JobOut", "ScheduleOut", "AuditOut", "PresetOut", "UserOut"} <= {m.__name__ for m in timed}
    assert [m.__name__ for m in timed if not issubclass(m, Out)] == []


class InProcess:
    """An app of create_app's, with a route that fails, served by uvicorn in a thread."""

    def __init__(self, app: FastAPI) -> None:
        self.port = free_port()
        config = uvicorn.Config(app, host="127.0.0.1", port=self.port, lifespan="off", log_level="critical")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> InProcess:
        self.thread.start()
        deadline = time.monotonic() + 10.0
        while not self.server.started:
            assert time.monotonic() < deadline, "uvicorn did not start"
            time.sleep(0.01)
        return self

    def __exit__(self, *_: object) -> None:
        self.server.should_exit = True
        self.thread.join(10.0)


def test_an_unhandled_error_is_a_500_with_the_headers_audited_and_the_connection_kept(tmp_path: Path):
    url = f"sqlite:///{tmp_path / 'pamlab.db'}"
    migrate(url)
    sessions = session_factory(make_engine(url))
    app = create_app(Settings(viser_port=0, database_url=url))
    writer = AuditLog(sessions)
    # what AuditGuard reads of the services: where audit rows go
    app.state.services = types.SimpleNamespace(
        users=types.SimpleNamespace(sessions=sessions), control=types.SimpleNamespace(audit=writer)
    )

    @app.api_route("/api/boom", methods=["GET", "POST"])
    async def boom() -> None:
        raise RuntimeError("a defect")

    try:
        with InProcess(app) as served:
            connection = http.client.HTTPConnection("127.0.0.1", served.port, timeout=10)
            first = None
            for method in ("GET", "POST", "GET"):
                connection.request(method, "/api/boom")
                answer = connection.getresponse()
                body = answer.read()
                first = first or connection.sock
                assert connection.sock is first, "the connection was dropped after the 500"
                assert answer.status == 500 and b"internal error" in body
                for name in ("x-content-type-options", "referrer-policy", "x-frame-options"):
                    assert answer.getheader(name), name
                assert answer.getheader("cache-control") == "no-store"
            connection.close()
    finally:
        writer.stop()
    rows = audit_log(sessions, AuditQuery(outcome="error"))
    assert [(r["request"]["path"], r["detail"]) for r in rows] == [("/api/boom", "HTTP 500")]


def test_docs_come_from_this_service_under_a_csp():
    app = create_app(Settings(viser_port=0))
    with InProcess(app) as served, httpx.Client(base_url=f"http://127.0.0.1:{served.port}") as client:
        docs = client.get("/docs")
        assert docs.status_code == 200
        html = docs.text
        assert re.findall(r"https?://", html) == [], "the page loads nothing from elsewhere"
        for asset in ("swagger-ui-bundle.js", "swagger-ui.css"):
            assert f"{SWAGGER_UI}/{asset}" in html
            served = client.get(f"{SWAGGER_UI}/{asset}")
            assert served.status_code == 200 and len(served.content) > 10_000
            assert (STATIC / "node_modules" / "swagger-ui-dist" / asset).is_file()
        csp = docs.headers["content-security-policy"]
        scripts = re.findall(r"<script>(.*?)</script>", html, re.DOTALL)
        assert len(scripts) == 1
        digest = base64.b64encode(hashlib.sha256(scripts[0].encode()).digest()).decode()
        assert f"script-src 'self' 'sha256-{digest}';" in csp and "unsafe-eval" not in csp
        assert "'unsafe-inline'" not in csp.split("script-src")[1].split(";")[0]
        redirect = client.get("/docs/oauth2-redirect")
        assert redirect.status_code == 200 and "sha256-" in redirect.headers["content-security-policy"]
        assert client.get("/redoc").status_code == 404  # it would come from a CDN
        assert client.get("/").headers["content-security-policy"] == PAGE_CSP
