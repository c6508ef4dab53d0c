"""The 3D view through the web process: /view3d/ is viser's page (its browser client's files, served here
from the viser package: viser's own port serves no files) and /view3d its WebSocket, relayed to viser,
which listens on loopback only, to a signed-in browser. The relay carries the web process's per-start key
(app/view3d.py), without which viser's WebSocket is closed before it opens.

An iframe cannot send a bearer header, so POST /api/view3d/session sets a cookie that only /view3d sees
(HttpOnly, SameSite=Strict): a token scoped to the 3D view (the API refuses it), expiring with the caller's
own. Every request and connection there is checked against it and the user as the database has it now,
and the WebSocket is closed when the token expires or its user changes.
"""

from __future__ import annotations

import asyncio
import mimetypes
import time
from pathlib import Path
from typing import Annotated
from urllib.parse import unquote

from fastapi import APIRouter, Cookie, HTTPException, Request, Response, WebSocket, status
from fastapi.responses import FileResponse, RedirectResponse

from app.api.deps import Services, ServicesDep, Viewer, principal_from_token
from app.api.ws_auth import refuse, token_user
from app.api.ws_relay import relay
from app.auth import Principal
from app.schemas import api as s
from app.schemas.common import errors
from app.view3d import CLIENT_FILES, PROXY_KEY, PROXY_KEY_HEADER

COOKIE = "pamlab_view3d"
SCOPE = "view3d"
VIEW_PATH = "/view3d"
LOOPBACK = "127.0.0.1"
MAX_MESSAGE_BYTES = 50 * 1024 * 1024  # viser's own limit
# the panel's rules for viser's page (static/css/view3d-frame.css): viser has no option to keep its notices
# off the arm, and the panel says itself where WebGL runs in software (static/js/view3d.js)
FRAME_STYLE = b'<link rel="stylesheet" href="/css/view3d-frame.css">'

router = APIRouter()


@router.post("/api/view3d/session", responses=errors(401, 404))
def view3d_session(request: Request, response: Response, svc: ServicesDep, user: Viewer) -> s.View3dOut:
    """A cookie for /view3d, for as long as the caller's token lasts."""
    if not svc.settings.viser_port:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the 3D view is off (viser_port 0)")
    response.set_cookie(
        COOKIE,
        svc.tokens.issue(user, scope=SCOPE),
        max_age=max(1, int(user.expires_at - time.time())),
        path=VIEW_PATH,
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https",
    )
    return s.View3dOut(path=f"{VIEW_PATH}/")


def _viewer(svc: Services, token: str | None) -> Principal:
    if not token:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "sign in to the panel first")
    return principal_from_token(svc, token, scope=SCOPE)


@router.get(VIEW_PATH, include_in_schema=False)
def view3d_root() -> RedirectResponse:
    return RedirectResponse(f"{VIEW_PATH}/")


@router.get(VIEW_PATH + "/{path:path}", include_in_schema=False)
async def view3d_page(request: Request, path: str, pamlab_view3d: Annotated[str | None, Cookie()] = None) -> Response:
    svc: Services = request.app.state.services
    await asyncio.to_thread(_viewer, svc, pamlab_view3d)
    if not svc.settings.viser_port:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "the 3D view is off")
    source = client_file(path)
    if source is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, "not a file of the 3D view")
    headers = {"cache-control": "no-store"}
    if source.suffix.lower() == ".html":  # viser's page, with the panel's rules for its notices linked in
        page = source.read_bytes().replace(b"</head>", FRAME_STYLE + b"</head>", 1)
        return Response(page, media_type=_media_type(source), headers=headers)
    return FileResponse(source, media_type=_media_type(source), headers=headers)


def client_file(path: str) -> Path | None:
    """The file of viser's browser client at this URL path (its index for the folder), or None: no path
    leaves the client's folder (segments, as viser's own server checks them, after URL decoding)."""
    segments = [part for part in unquote(path).replace("\\", "/").split("/") if part and part != "."]
    if any(part == ".." for part in segments):
        return None
    source = CLIENT_FILES.joinpath(*segments) if segments else CLIENT_FILES / "index.html"
    return source if source.is_file() else None


# as viser's own server types them: a guessed type for .js can be wrong on some systems
_TYPES = {".js": "application/javascript", ".css": "text/css; charset=utf-8", ".html": "text/html; charset=utf-8"}


def _media_type(source: Path) -> str:
    return _TYPES.get(source.suffix.lower()) or mimetypes.guess_type(source.name)[0] or "application/octet-stream"


@router.websocket(VIEW_PATH)
async def view3d_socket(websocket: WebSocket, pamlab_view3d: Annotated[str | None, Cookie()] = None) -> None:
    svc: Services = websocket.app.state.services
    if not svc.settings.viser_port:
        await refuse(websocket, "not here")
        return
    await relay(
        websocket,
        svc,
        lambda: _socket_viewer(svc, pamlab_view3d),
        f"ws://{LOOPBACK}:{svc.settings.viser_port}/",
        unavailable="3D view unavailable",
        ended="3D view closed",
        additional_headers={PROXY_KEY_HEADER: PROXY_KEY},  # viser closes a socket without it
        max_size=MAX_MESSAGE_BYTES,
    )


async def _socket_viewer(svc: Services, token: str | None) -> Principal | str:
    user = await token_user(svc, token, scope=SCOPE) if token else None
    return user if isinstance(user, Principal) else "sign in to the panel first"
