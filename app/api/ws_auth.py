"""The signed-in opening and end of every WebSocket of the web process (WS /ws/telemetry, /ws/foxglove,
/view3d): the Origin check, the user of a ticket or a token as the database has it now, the close code
and reason of a refusal (1008), and the close once the session ends.

A ticket (single use, 30 s, from POST /api/ws-ticket) is how a browser signs a socket in: it cannot set
headers on one, and a bearer token in the URL would end up in access logs and histories.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Awaitable, Callable
from contextlib import suppress

from fastapi import HTTPException, WebSocket, WebSocketDisconnect, status

from app.api.deps import Services, principal_from_token, session_ended
from app.auth import Principal

SESSION_CHECK_S = 0.5  # how often the token's expiry and changes to users made here are looked at
USER_RECHECK_S = 10.0  # how often the user is read again regardless (changes made by `pamlab user ...`)
FOREIGN_ORIGIN = "foreign origin"


def origin_allowed(websocket: WebSocket, svc: Services) -> bool:
    origin = websocket.headers.get("origin")
    if origin is None:
        return True  # not a browser
    host = websocket.headers.get("host", "")
    return origin in (f"http://{host}", f"https://{host}", *svc.settings.allowed_origins)


async def ticket_user(svc: Services, ticket: str) -> Principal | str:
    """The ticket's user as the database has it now (removed, or signed out since the ticket: refused),
    or why not."""
    user = svc.tickets.take(ticket)
    if user is None:
        return "unknown, used or expired ticket"
    problem = session_ended(user, await asyncio.to_thread(svc.users.by_id, user.user_id))
    return problem if problem is not None else user


async def token_user(svc: Services, token: str, scope: str | None = None) -> Principal | str:
    """The token's user as the database has it now (app/api/deps.py principal_from_token), or why not."""
    try:
        return await asyncio.to_thread(principal_from_token, svc, token, scope)
    except HTTPException as exc:
        return str(exc.detail)


async def refuse(websocket: WebSocket, reason: str) -> None:
    """Close a socket not accepted (a handshake refused) or accepted, with the policy code and the reason."""
    await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason=reason)


async def signed_in(
    websocket: WebSocket, svc: Services, sign_in: Callable[[], Awaitable[Principal | str]]
) -> Principal | None:
    """The user of a socket still to be accepted: its Origin checked first, then sign_in(); a refusal
    closes the socket with its reason and answers None."""
    if not origin_allowed(websocket, svc):
        await refuse(websocket, FOREIGN_ORIGIN)
        return None
    user = await sign_in()
    if isinstance(user, str):
        await refuse(websocket, user)
        return None
    return user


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
        await refuse(websocket, reason)
