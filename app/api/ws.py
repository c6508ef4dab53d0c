"""WS /ws/telemetry: live samples at the client's rate, acknowledgements and events.

Browsers cannot set headers on a WebSocket, and a bearer token in the URL would end up in access logs, so a
client signs in with ?ticket= (single use, from POST /api/ws-ticket) or with {"token": "..."} as its first
message; a ticket's user is checked against the database before the socket is accepted. A foreign Origin is
refused. The connection is closed when its token expires or its session ends (user removed, another role or
password, signed out everywhere). A client may send {"rate_hz": N} at any time.
"""

from __future__ import annotations

import asyncio
import json
import uuid
from contextlib import suppress

from fastapi import APIRouter, WebSocket, WebSocketDisconnect, status

from app.api.deps import Services
from app.api.ws_auth import FOREIGN_ORIGIN, end_with_session, origin_allowed, refuse, ticket_user, token_user
from app.auth import Principal

router = APIRouter()
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 1000.0
SIGN_IN_WAIT_S = 5.0  # for the first message, when no ticket came with the URL


@router.websocket("/ws/telemetry")
async def telemetry(websocket: WebSocket, ticket: str = "", rate_hz: float = 50.0) -> None:
    svc: Services = websocket.app.state.services
    if not origin_allowed(websocket, svc):
        await refuse(websocket, FOREIGN_ORIGIN)
        return
    if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
        await refuse(websocket, "rate_hz must be 1..1000")
        return
    user: Principal | str | None = await ticket_user(svc, ticket) if ticket else None
    if isinstance(user, str):
        await refuse(websocket, user)
        return
    await websocket.accept()
    if user is None:
        user = await _first_message_sign_in(websocket, svc)
        if user is None:
            await refuse(websocket, "sign in first")
            return
    guard = asyncio.create_task(end_with_session(websocket, svc, user))
    sub = svc.hub.subscribe(rate_hz)
    session_id = uuid.uuid4().hex
    presence = svc.runs.presence
    if presence is not None:
        presence.connect(session_id)
    await websocket.send_text(
        json.dumps(
            {"type": "hello", "user": user.username, "role": user.role, "rate_hz": rate_hz, "session_id": session_id}
        )
    )

    async def pump() -> None:
        while True:
            await websocket.send_text(await sub.queue.get())
            sub.sent += 1

    async def receive() -> None:
        while True:
            message = await websocket.receive_text()
            with suppress(ValueError, TypeError, KeyError):
                wanted = float(json.loads(message)["rate_hz"])
                if MIN_RATE_HZ <= wanted <= MAX_RATE_HZ:
                    sub.rate_hz = wanted

    # whichever ends first ends the connection: the client leaves, it reads too slowly, or its session ends
    tasks = [
        asyncio.create_task(pump()),
        asyncio.create_task(receive()),
        asyncio.create_task(sub.too_slow.wait()),
        guard,
    ]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for task in tasks:
            task.cancel()
        for task in tasks:
            with suppress(BaseException):
                await task  # collect the disconnect (or the cancel) so nothing is left unretrieved
        svc.hub.unsubscribe(sub)
        if presence is not None:
            presence.disconnect(session_id)
    if sub.too_slow.is_set():
        # a client that reads nothing: its socket may not even take a close frame, so don't wait long
        with suppress(Exception):
            await asyncio.wait_for(
                websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="too slow: backlog full"), 1.0
            )


async def _first_message_sign_in(websocket: WebSocket, svc: Services) -> Principal | None:
    try:
        message = await asyncio.wait_for(websocket.receive_text(), SIGN_IN_WAIT_S)
        token = json.loads(message)["token"]
    except (TimeoutError, ValueError, TypeError, KeyError, WebSocketDisconnect):
        return None
    if not isinstance(token, str):
        return None
    user = await token_user(svc, token)
    return user if isinstance(user, Principal) else None
