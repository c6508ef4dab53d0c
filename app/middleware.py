"""The web process's ASGI layers around the app, outermost first: security headers, a last-resort 500,
the audit guard, the request-size limit (with its check for lone surrogates). create_app (app/main.py)
stacks them."""

from __future__ import annotations

import asyncio
import json
import logging
import re
from collections.abc import Awaitable, Callable, Iterable
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.services import audit
from app.services.audit import AuditLog

log = logging.getLogger("pamlab")


class BodyLimit:
    """413 for a request body over the limit, declared or streamed (chunked): the body is read here, up to
    the limit, before the app sees any of it, so no parser in the app can turn the overflow into a 400."""

    def __init__(self, app: Any, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", [])).get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.limit:
            await _too_large(send, self.limit)
            return
        body = bytearray()
        while True:
            message = await receive()
            if message["type"] != "http.request":
                break  # the client went away: the app will see the disconnect
            body += message.get("body", b"")
            if len(body) > self.limit:
                await _too_large(send, self.limit)
                return
            if not message.get("more_body", False):
                break
        where = _lone_surrogate(bytes(body))
        if where is not None:
            await _unprocessable_text(send, where)
            return
        first: dict[str, Any] | None = (
            {"type": "http.request", "body": bytes(body), "more_body": False}
            if message["type"] == "http.request"
            else message
        )

        async def replay() -> dict[str, Any]:
            nonlocal first
            if first is not None:
                message, first = first, None
                return message
            return await receive()

        await self.app(scope, replay, send)


async def _too_large(send: Callable[[dict[str, Any]], Awaitable[None]], limit: int) -> None:
    body = f'{{"detail":"request body over {limit} bytes"}}'.encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


# a UTF-16 surrogate as a JSON escape, or as the bytes Python's JSON decoder lets through ("surrogatepass")
_SURROGATE = re.compile(rb"\\u[dD][89a-fA-F][0-9a-fA-F]{2}|\xed[\xa0-\xbf]")


def _lone_surrogate(body: bytes) -> list[str | int] | None:
    """Where a JSON body holds a lone surrogate (half of a UTF-16 pair, no character): no part of the app can
    encode it back, into an answer, a log line or the database. The location, or None."""
    if _SURROGATE.search(body) is None:
        return None
    try:
        document = json.loads(body)
    except ValueError:
        return None  # not JSON: the route's own parser refuses it
    return _surrogate_in(document, ["body"])


def _surrogate_in(value: Any, loc: list[str | int]) -> list[str | int] | None:
    if isinstance(value, str):
        return loc if _has_surrogate(value) else None
    items: Iterable[tuple[str | int, Any]]
    if isinstance(value, dict):
        for key in value:
            if _has_surrogate(key):
                return [*loc, _escaped(key)]
        items = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = _surrogate_in(item, [*loc, key])
        if found is not None:
            return found
    return None


def _has_surrogate(text: str) -> bool:
    # paired escapes were joined into one character by the decoder: what is left in this range is alone
    return any("\ud800" <= ch <= "\udfff" for ch in text)


def _escaped(text: str) -> str:
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


async def _unprocessable_text(send: Callable[[dict[str, Any]], Awaitable[None]], loc: list[str | int]) -> None:
    error = {"loc": loc, "msg": "a lone UTF-16 surrogate is not a character", "type": "string_unicode"}
    body = json.dumps({"detail": [error]}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 422,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


MUTATING = frozenset({"POST", "PUT", "PATCH", "DELETE"})
# requests that change nothing, though sent as POST: not audited
UNAUDITED = frozenset({"/api/trajectory/preview", "/api/auth/token", "/api/ws-ticket", "/api/view3d/session"})
OUTCOMES = {401: "denied", 403: "denied", 413: "invalid", 422: "invalid"}
ESTOP = "/api/estop"  # audited off the request path (it waits on nothing), except when refused at the door


class AuditGuard:
    """Every request that changes something or tries to has an audit row, committed before its answer is
    sent: the services write the rows that carry detail; a request that ended before reaching one (no token,
    wrong role, invalid input, unknown id, body too large) gets its row here."""

    def __init__(
        self,
        app: Any,
        sessions: Callable[[], sessionmaker[Session] | None],
        audit_log: Callable[[], AuditLog | None] = lambda: None,
    ) -> None:
        self.app = app
        self.sessions = sessions
        self.audit_log = audit_log

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        path = scope.get("path", "")
        if (
            scope["type"] != "http"
            or scope.get("method") not in MUTATING
            or not path.startswith("/api/")
            or path in UNAUDITED
        ):
            await self.app(scope, receive, send)
            return
        rows = audit.rows_this_request()

        async def audited_send(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start" and not rows:
                code = int(message["status"])
                if path != ESTOP or code in (401, 403, 413, 422):
                    await asyncio.to_thread(self._record, scope, code)
            await send(message)

        await self.app(scope, receive, audited_send)

    def _record(self, scope: dict[str, Any], code: int) -> None:
        sessions = self.sessions()
        if sessions is None:
            return
        principal = scope.get("state", {}).get("principal")
        route = scope.get("route")
        action = getattr(route, "name", None) or f"{scope['method']} {scope['path'][:40]}"
        outcome = "applied" if code < 300 else OUTCOMES.get(code, "refused" if code < 500 else "error")
        actor = principal.username if principal is not None else audit.ANONYMOUS
        request = {"method": scope["method"], "path": scope["path"][:200]}
        log_ = self.audit_log()
        if log_ is not None:  # stored now, or queued while the database refuses it
            log_.now(actor, action, request, outcome, f"HTTP {code}")
        else:
            audit.record(sessions, actor, action, request, outcome, f"HTTP {code}")


class LastResort:
    """An exception no handler took is logged and answered with a plain 500, and goes no further: passed on,
    Starlette's outermost layer would answer it past the security headers, and uvicorn would then drop the
    connection, failing the client's next request on it too. Once a response has started there is no clean
    answer left to give, and the exception is passed on."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = False

        async def noting_send(message: dict[str, Any]) -> None:
            nonlocal started
            started = started or message["type"] == "http.response.start"
            await send(message)

        try:
            await self.app(scope, receive, noting_send)
        except Exception:
            if started:
                raise
            log.exception("unhandled error in %s %s", scope.get("method"), scope.get("path"))
            body = b'{"detail":"internal error; the service log has the cause"}'
            headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
            await send({"type": "http.response.start", "status": 500, "headers": headers})
            await send({"type": "http.response.body", "body": body})


SECURITY_HEADERS = [
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"SAMEORIGIN"),  # the panel frames the 3D view; nothing else frames either
]
# RFC 6749 5.1 for the token, and every other API answer: none is for a shared cache or the disk
API_HEADERS = [(b"cache-control", b"no-store")]


class SecurityHeaders:
    """Headers a browser needs to keep a page of this service from being sniffed, framed, leaked or cached;
    on every answer, 500s included (the outermost of the app's layers, outside LastResort)."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        path = scope.get("path", "")
        if path.startswith("/api/"):
            wanted = [*SECURITY_HEADERS, *API_HEADERS, (b"content-security-policy", API_CSP.encode())]
        elif path.startswith("/view3d"):
            wanted = SECURITY_HEADERS
        else:  # the panel, /docs (which brings a CSP of its own), /openapi.json
            wanted = [*SECURITY_HEADERS, (b"content-security-policy", PAGE_CSP.encode())]

        async def with_headers(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                present = {name.lower() for name, _ in message.get("headers", [])}
                extra = [(name, value) for name, value in wanted if name not in present]
                message = {**message, "headers": [*message.get("headers", []), *extra]}
            await send(message)

        await self.app(scope, receive, with_headers)


# What a page of the panel may load: its own scripts only (no inline script, no eval), styles inline too
# (Plotly sets style attributes), images from itself or drawn (data:, blob:), its API and WebSocket ('self'
# is ws: and wss: too), the 3D view in a frame. /view3d is viser's page, with its own needs: not covered.
PAGE_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "font-src 'self' data:; connect-src 'self'; frame-src 'self'; object-src 'none'; "
    "base-uri 'none'; form-action 'self'; frame-ancestors 'self'"
)
API_CSP = "default-src 'none'; frame-ancestors 'none'"  # an answer of the API opened as a page runs nothing
