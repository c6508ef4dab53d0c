"""A signed-in WebSocket relayed to a server on loopback (Foxglove live's, viser's): signed in as
app/api/ws_auth.py signed_in opens it, the same subprotocols offered upstream, accepted with the one
upstream chose, messages passed both ways (the client's through a filter), closed when either side goes
or the session ends (app/api/ws_auth.py end_with_session)."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable, Mapping
from contextlib import suppress
from typing import Any

import websockets
from fastapi import WebSocket, WebSocketDisconnect, status

from app.api.deps import Services
from app.api.ws_auth import end_with_session, signed_in
from app.auth import Principal

# what of a client's ASGI message goes upstream (None: nothing)
Forward = Callable[[Mapping[str, Any]], str | bytes | None]


def forward_all(message: Mapping[str, Any]) -> str | bytes | None:
    return message.get("bytes") if message.get("bytes") is not None else message.get("text")


async def relay(
    websocket: WebSocket,
    svc: Services,
    sign_in: Callable[[], Awaitable[Principal | str]],
    url: str,
    *,
    unavailable: str,
    ended: str,
    forward: Forward = forward_all,
    opened: Callable[[], None] | None = None,
    closed: Callable[[], None] | None = None,
    **connect: Any,
) -> None:
    """Sign the socket (not yet accepted) in, then relay it to url until either side ends or the user's
    session does. A refusal: closed 1008 with its reason; a server that does not answer: closed 1011 with
    `unavailable`; the server closing: `ended`. opened and closed are called once the socket is accepted
    and when it ends; connect goes to websockets.connect."""
    user = await signed_in(websocket, svc, sign_in)
    if user is None:
        return
    offered = websocket.scope.get("subprotocols", [])
    try:
        upstream = await websockets.connect(
            url, subprotocols=[websockets.Subprotocol(p) for p in offered] or None, compression=None, **connect
        )
    except (OSError, websockets.WebSocketException):
        await websocket.close(code=status.WS_1011_INTERNAL_ERROR, reason=unavailable)
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    if opened is not None:
        opened()
    guard = asyncio.create_task(end_with_session(websocket, svc, user))

    async def to_client() -> None:
        async for message in upstream:
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await websocket.send_text(message)
        with suppress(RuntimeError, OSError, WebSocketDisconnect):
            await websocket.close(reason=ended)

    downstream = asyncio.create_task(to_client())
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            passed = forward(message)
            if passed is not None:
                await upstream.send(passed)
    except (WebSocketDisconnect, RuntimeError, websockets.ConnectionClosed):
        pass
    finally:
        if closed is not None:
            closed()
        guard.cancel()
        downstream.cancel()
        await upstream.close()
        with suppress(RuntimeError, OSError, WebSocketDisconnect):  # the client went first
            await websocket.close()
