"""WS /ws/telemetry: live samples at the client's rate, acknowledgements and events.

The token comes as ?token= (browsers cannot set headers on a WebSocket); a foreign Origin is refused.
A client may send {"rate_hz": N} at any time.
"""

from __future__ import annotations

import asyncio
import json
import uuid
from contextlib import suppress

from fastapi import APIRouter, HTTPException, WebSocket, status

from app.api.deps import Services, principal_from_token

router = APIRouter()
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 1000.0


def origin_allowed(websocket: WebSocket, svc: Services) -> bool:
    origin = websocket.headers.get("origin")
    if origin is None:
        return True  # not a browser
    host = websocket.headers.get("host", "")
    return origin in (f"http://{host}", f"https://{host}", *svc.settings.allowed_origins)


@router.websocket("/ws/telemetry")
async def telemetry(websocket: WebSocket, token: str = "", rate_hz: float = 50.0) -> None:
    svc: Services = websocket.app.state.services
    if not origin_allowed(websocket, svc):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="foreign origin")
        return
    try:
        user = principal_from_token(svc, token)
    except HTTPException:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="sign in first")
        return
    if not MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ:
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="rate_hz must be 1..1000")
        return
    await websocket.accept()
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

    tasks = [asyncio.create_task(pump()), asyncio.create_task(receive()), asyncio.create_task(sub.too_slow.wait())]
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
