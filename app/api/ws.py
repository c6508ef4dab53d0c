"""WS /ws/telemetry: live samples at the client's rate, acknowledgements and events.

The token comes as ?token= (browsers cannot set headers on a WebSocket); a foreign Origin is refused.
A client may send {"rate_hz": N} at any time.
"""

from __future__ import annotations

import asyncio
import json
from contextlib import suppress

from fastapi import APIRouter, HTTPException, WebSocket, WebSocketDisconnect, status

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
    await websocket.send_text(
        json.dumps({"type": "hello", "user": user.username, "role": user.role, "rate_hz": rate_hz})
    )

    async def pump() -> None:
        while True:
            await websocket.send_text(await sub.queue.get())
            sub.sent += 1

    sender = asyncio.create_task(pump())
    try:
        while True:
            message = await websocket.receive_text()
            with suppress(ValueError, TypeError, KeyError):
                wanted = float(json.loads(message)["rate_hz"])
                if MIN_RATE_HZ <= wanted <= MAX_RATE_HZ:
                    sub.rate_hz = wanted
    except WebSocketDisconnect:
        pass
    finally:
        sender.cancel()
        svc.hub.unsubscribe(sub)
