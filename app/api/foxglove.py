"""WS /ws/foxglove: Foxglove live (app/foxglove_live.py), signed in, relayed to the SDK's loopback server.

The Foxglove app speaks only its protocol on a socket, so it cannot send a token as the panel's first
message: a client signs in with ?ticket= (single use, 30 s, from POST /api/ws-ticket: a URL ends up in
logs and histories, so never the bearer token itself) or, where it can set headers, `Authorization: Bearer`.
The user is checked against the database before the socket opens; a foreign Origin is refused; the
connection is closed when the token expires or the session ends, as on WS /ws/telemetry. Any signed-in
role may watch: the server takes no command (no client publishing, services or parameters), and only the
subscription messages of the protocol are passed on to it.
"""

from __future__ import annotations

import asyncio
import json
from contextlib import suppress

import websockets
from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect, status

from app.api.deps import Services, principal_from_token, session_ended
from app.api.ws import end_with_session, origin_allowed
from app.auth import Principal
from app.foxglove_live import LOOPBACK, FoxgloveLive

router = APIRouter()
PATH = "/ws/foxglove"
# what a subscriber may ask of the server: everything else of the protocol is for capabilities it lacks
CLIENT_OPS = frozenset({"subscribe", "unsubscribe"})
MAX_CLIENT_MESSAGE_BYTES = 64 * 1024


async def _sign_in(websocket: WebSocket, svc: Services, ticket: str) -> Principal | str:
    """The user, or why not."""
    if ticket:
        user = svc.tickets.take(ticket)
        if user is None:
            return "unknown, used or expired ticket"
        problem = session_ended(user, await asyncio.to_thread(svc.users.by_id, user.user_id))
        return problem if problem is not None else user
    scheme, _, token = websocket.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not token:
        return "sign in: ?ticket= from POST /api/ws-ticket, or Authorization: Bearer"
    try:
        return await asyncio.to_thread(principal_from_token, svc, token)
    except HTTPException as exc:
        return str(exc.detail)


@router.websocket(PATH)
async def foxglove_socket(websocket: WebSocket, ticket: str = "") -> None:
    svc: Services = websocket.app.state.services
    live: FoxgloveLive | None = getattr(websocket.app.state, "foxglove", None)
    if live is None:
        await websocket.close(
            code=status.WS_1008_POLICY_VIOLATION, reason="Foxglove live is off (PAMLAB_FOXGLOVE_PORT)"
        )
        return
    if not origin_allowed(websocket, svc):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="foreign origin")
        return
    user = await _sign_in(websocket, svc, ticket)
    if isinstance(user, str):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=user)
        return
    offered = websocket.scope.get("subprotocols", [])
    try:
        upstream = await websockets.connect(
            f"ws://{LOOPBACK}:{live.port}/",
            subprotocols=[websockets.Subprotocol(p) for p in offered] or None,
            compression=None,
        )
    except (OSError, websockets.WebSocketException):
        await websocket.close(code=status.WS_1011_INTERNAL_ERROR, reason="Foxglove live unavailable")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    live.relay_opened()
    guard = asyncio.create_task(end_with_session(websocket, svc, user))

    async def to_client() -> None:
        async for message in upstream:
            if isinstance(message, bytes):
                await websocket.send_bytes(message)
            else:
                await websocket.send_text(message)
        with suppress(RuntimeError, OSError, WebSocketDisconnect):
            await websocket.close(reason="Foxglove live closed")

    downstream = asyncio.create_task(to_client())
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            text = message.get("text")
            if text is not None and len(text) <= MAX_CLIENT_MESSAGE_BYTES and _subscription(text):
                await upstream.send(text)
            # binary frames are a client's own publishing: the server offers none, so they go nowhere
    except (WebSocketDisconnect, RuntimeError, websockets.ConnectionClosed):
        pass
    finally:
        live.relay_closed()
        guard.cancel()
        downstream.cancel()
        await upstream.close()
        with suppress(RuntimeError, OSError, WebSocketDisconnect):  # the client went first
            await websocket.close()


def _subscription(text: str) -> bool:
    try:
        op = json.loads(text).get("op")
    except (ValueError, AttributeError):
        return False
    return op in CLIENT_OPS
