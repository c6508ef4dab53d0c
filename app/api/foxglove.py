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

import json
from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter, WebSocket, status

from app.api.deps import Services
from app.api.ws_auth import ticket_user, token_user
from app.api.ws_relay import relay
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
        return await ticket_user(svc, ticket)
    scheme, _, token = websocket.headers.get("authorization", "").partition(" ")
    if scheme.lower() != "bearer" or not token:
        return "sign in: ?ticket= from POST /api/ws-ticket, or Authorization: Bearer"
    return await token_user(svc, token)


@router.websocket(PATH)
async def foxglove_socket(websocket: WebSocket, ticket: str = "") -> None:
    svc: Services = websocket.app.state.services
    live: FoxgloveLive | None = getattr(websocket.app.state, "foxglove", None)
    if live is None:
        await websocket.close(
            code=status.WS_1008_POLICY_VIOLATION, reason="Foxglove live is off (PAMLAB_FOXGLOVE_PORT)"
        )
        return
    await relay(
        websocket,
        svc,
        lambda: _sign_in(websocket, svc, ticket),
        f"ws://{LOOPBACK}:{live.port}/",
        unavailable="Foxglove live unavailable",
        ended="Foxglove live closed",
        forward=_subscription_only,
        opened=live.relay_opened,
        closed=live.relay_closed,
    )


def _subscription_only(message: Mapping[str, Any]) -> str | None:
    """A subscription message of the protocol; binary frames are a client's own publishing: the server
    offers none, so they go nowhere, and neither does anything else."""
    text = message.get("text")
    return text if text is not None and len(text) <= MAX_CLIENT_MESSAGE_BYTES and _subscription(text) else None


def _subscription(text: str) -> bool:
    try:
        op = json.loads(text).get("op")
    except (ValueError, AttributeError):
        return False
    return op in CLIENT_OPS
