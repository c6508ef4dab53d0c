"""PAMLAB_BEHIND_PROXY=1 (app/server.py): plain HTTP only on loopback for a proxy on this machine, and
requests only from the proxy's addresses, whose X-Forwarded-For alone names the client."""

from __future__ import annotations

import asyncio
from pathlib import Path
from typing import Any

import httpx
import pytest
from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.routing import Route

from app.server import ProxyOnly, exposure_problems
from app.settings import Settings
from tests.app.conftest import ADMIN_PASSWORD, start_server, stop_server


def test_behind_a_proxy_on_this_machine_plain_http_is_refused_off_loopback():
    on_all = Settings(host="0.0.0.0", behind_proxy=True, admin_password="a-long-password")
    problems = exposure_problems(on_all, users_exist=True)
    assert len(problems) == 1 and "bind 127.0.0.1" in problems[0] and "PAMLAB_PROXY_ADDRESSES" in problems[0]
    elsewhere = Settings(host="0.0.0.0", behind_proxy=True, proxy_addresses=["192.0.2.10"])
    assert exposure_problems(elsewhere, users_exist=True) == []
    assert exposure_problems(Settings(host="127.0.0.1", behind_proxy=True), users_exist=False) == []
    with_tls = Settings(host="0.0.0.0", ssl_certfile=Path("c.pem"), ssl_keyfile=Path("k.pem"), behind_proxy=True)
    assert exposure_problems(with_tls, users_exist=True) == []
    with pytest.raises(ValueError, match="not an IP address"):
        Settings(proxy_addresses=["proxy.example"])


async def _echo(request: Request) -> JSONResponse:
    client = request.client.host if request.client else None
    return JSONResponse({"client": client, "scheme": request.url.scheme})


ECHO = Starlette(routes=[Route("/", _echo)])


def _get(peer: str, headers: dict[str, str] | None = None) -> httpx.Response:
    app = ProxyOnly(ECHO, ["127.0.0.1", "192.0.2.0/28"])

    async def call() -> httpx.Response:
        transport = httpx.ASGITransport(app, client=(peer, 40000))
        async with httpx.AsyncClient(transport=transport, base_url="http://pamlab") as client:
            return await client.get("/", headers=headers)

    return asyncio.run(call())


def test_only_the_proxy_is_answered_and_only_its_forwarded_address_is_believed():
    direct = _get("198.51.100.7", {"X-Forwarded-For": "127.0.0.1"})
    assert direct.status_code == 403 and "reverse proxy" in direct.json()["detail"]
    forwarded = _get("127.0.0.1", {"X-Forwarded-For": "203.0.113.9", "X-Forwarded-Proto": "https"})
    assert forwarded.json() == {"client": "203.0.113.9", "scheme": "https"}
    assert _get("192.0.2.14", {"X-Forwarded-For": "203.0.113.10"}).json()["client"] == "203.0.113.10"
    assert _get("::ffff:127.0.0.1").status_code == 200  # an IPv4 peer on a dual-stack socket
    assert _get("192.0.2.16").status_code == 403  # just outside the network


def test_a_websocket_from_past_the_proxy_is_closed_before_it_opens():
    sent: list[dict[str, Any]] = []
    reached: list[str] = []

    async def app(scope: dict[str, Any], receive: Any, send: Any) -> None:
        reached.append(scope["type"])

    async def receive() -> dict[str, Any]:
        return {"type": "websocket.connect"}

    async def send(message: dict[str, Any]) -> None:
        sent.append(message)

    scope = {"type": "websocket", "client": ("198.51.100.7", 1), "headers": [], "path": "/ws/telemetry"}
    asyncio.run(ProxyOnly(app, ["127.0.0.1"])(scope, receive, send))
    assert reached == [] and sent == [{"type": "websocket.close", "code": 1008, "reason": "only through the proxy"}]


def test_a_service_behind_a_proxy_answers_the_proxy_only_and_throttles_the_forwarded_client(tmp_path: Path):
    # the proxy at 127.0.0.1 (where the start-up's health polls come from); anyone else at 127.0.0.3
    server = start_server(
        f"sqlite:///{tmp_path / 'pamlab.db'}",
        tmp_path / "serve.log",
        env={"PAMLAB_BEHIND_PROXY": "1", "PAMLAB_PROXY_ADDRESSES": '["127.0.0.1"]'},
    )
    try:
        form = {"username": "admin", "password": ADMIN_PASSWORD}
        past = httpx.HTTPTransport(local_address="127.0.0.3")
        with httpx.Client(base_url=server.url, transport=past, timeout=30) as past_the_proxy:
            assert past_the_proxy.post("/api/auth/token", data=form).status_code == 403
        with httpx.Client(base_url=server.url, timeout=30) as proxy:
            answer = proxy.post("/api/auth/token", data=form, headers={"X-Forwarded-For": "203.0.113.9"})
            assert answer.status_code == 200
            token = answer.json()["access_token"]
            rows = proxy.get("/api/audit", params={"limit": 20}, headers={"Authorization": f"Bearer {token}"}).json()
        signed_in = [r["request"]["client"] for r in rows if r["action"] == "sign_in" and r["outcome"] == "applied"]
        assert signed_in == ["203.0.113.9"]
    finally:
        stop_server(server)
