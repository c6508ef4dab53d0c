"""viser's port (app/view3d.py) opens its WebSocket, the arm's state, only to the web process's /view3d
proxy, which carries the per-start key, and serves no files (the web process serves viser's client at
/view3d/, signed in); and the view refuses to move to another port by itself."""

from __future__ import annotations

import asyncio
import math
import socket
from collections.abc import Iterator

import httpx
import pytest
import viser
import websockets

from app.api.view3d import client_file
from app.view3d import CLIENT_FILES, PROXY_KEY, PROXY_KEY_HEADER, ArmView, ViewPortTaken
from tests.app.conftest import free_port


@pytest.fixture(scope="module")
def view() -> Iterator[ArmView]:
    v = ArmView("127.0.0.1", free_port(), lambda: None)
    v.show(math.radians(45), math.nan, 3e5, 5.0)
    yield v
    v.stop()


async def _first_message(port: int, headers: dict[str, str]) -> str:
    url = f"ws://127.0.0.1:{port}/"
    try:
        async with websockets.connect(
            url, additional_headers=headers, subprotocols=[websockets.Subprotocol(f"viser-v{viser.__version__}")]
        ) as ws:
            message = await asyncio.wait_for(ws.recv(), 10)
            return f"message of {len(message)} bytes"
    except websockets.exceptions.ConnectionClosed as exc:
        return f"closed {exc.rcvd.code if exc.rcvd else ''}"


def test_a_websocket_straight_to_viser_is_closed_before_its_first_message(view: ArmView):
    port = view.server.get_port()
    assert asyncio.run(_first_message(port, {})) == "closed 1008"
    assert asyncio.run(_first_message(port, {PROXY_KEY_HEADER: "guessed"})) == "closed 1008"
    assert asyncio.run(_first_message(port, {PROXY_KEY_HEADER: PROXY_KEY})).startswith("message of")


def test_viser_port_serves_no_file_to_anyone(view: ArmView):
    # before: 200 and viser's index.html (and every file of its client) to any process on the machine
    base = f"http://127.0.0.1:{view.server.get_port()}"
    for path, headers in (("/", {}), ("/index.html", {}), ("/", {PROXY_KEY_HEADER: PROXY_KEY})):
        answer = httpx.get(base + path, headers=headers, timeout=10)
        assert answer.status_code in (400, 426), (path, answer.status_code)
        assert b"<html" not in answer.content.lower()


def test_the_web_process_serves_viser_client_files_and_nothing_outside_them():
    index = client_file("")
    assert index == CLIENT_FILES / "index.html" and b"<html" in index.read_bytes().lower()
    assert client_file("index.html") == client_file("./index.html") == index
    for outside in ("../_viser.py", "build/../../_viser.py", "%2e%2e/_viser.py", "..\\_viser.py", "no-such-file.js"):
        assert client_file(outside) is None, outside


def test_the_view_does_not_move_to_another_port_when_its_own_is_taken():
    with socket.socket() as squatter:
        squatter.bind(("127.0.0.1", 0))
        squatter.listen()
        with pytest.raises(ViewPortTaken, match="is taken"):
            ArmView("127.0.0.1", squatter.getsockname()[1], lambda: None)
