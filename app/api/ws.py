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
import time
import uuid
from contextlib import suppress

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect, status

from app.api.deps import Services, principal_from_token, session_ended
from app.auth import Principal

router = APIRouter()
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 1000.0
SIGN_IN_WAIT_S = 5.0  # for the first message, when no ticket came with the URL
SESSION_CHECK_S = 0.5  # how often the token's expiry and changes to users made here are looked at
USER_RECHECK_S = 10.0  # how often the user is read again regardless (changes made by `pamlab user ...`)


def origin_allowed(websocket: WebSocket, svc: Services) -> bool:
    origin = websocket.headers.get("origin")
    if origin is None:
        return True  # not a browser
    host = websocket.headers.get("host", "")
    return origin in (f"http://{host}", f"https://{host}", *svc.settings.allowed_origins)


@router.websocket("/ws/telemetry")
async def telemetry(websocket: WebSocket, ticket: str = "", rate_hz: float = 50.0) -> None:
    svc: Services = websocket.app.state.services
    if not origin_allowed(websocket, svc):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="foreign origin")
        return
    if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="rate_hz must be 1..1000")
        return
    user = svc.tickets.take(ticket) if ticket else None
    if ticket and user is None:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="unknown, used or expired ticket")
        return
    if user is not None:
        # the ticket's user as the database has it now: removed, or signed out since the ticket, is refused
        problem = session_ended(user, await asyncio.to_thread(svc.users.by_id, user.user_id))
        if problem is not None:
            await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=problem)
            return
    await websocket.accept()
    if user is None:
        user = await _first_message_sign_in(websocket, svc)
        if user is None:
            await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="sign in first")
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
    try:
        return await asyncio.to_thread(principal_from_token, svc, token)
    except HTTPException:
        return None


async def end_with_session(websocket: WebSocket, svc: Services, user: Principal) -> None:
    """Close the connection once its token expires, or its user is removed, given another role or a new
    password, or signs out everywhere."""
    generation, checked = svc.users.generation, time.monotonic()
    while True:
        await asyncio.sleep(SESSION_CHECK_S)
        if time.time() >= user.expires_at:
            await _close(websocket, "token expired; sign in again")
            return
        if svc.users.generation == generation and time.monotonic() - checked < USER_RECHECK_S:
            continue
        generation, checked = svc.users.generation, time.monotonic()
        problem = session_ended(user, await asyncio.to_thread(svc.users.by_id, user.user_id))
        if problem is not None:
            await _close(websocket, problem)
            return


async def _close(websocket: WebSocket, reason: str) -> None:
    with suppress(RuntimeError, WebSocketDisconnect):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=reason)
