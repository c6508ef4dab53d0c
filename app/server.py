"""`pamlab serve`: the web process (uvicorn + FastAPI), which starts the control process and the database."""

from __future__ import annotations

import ipaddress
import json
import logging
import os
import sys
from collections.abc import Awaitable, Callable
from typing import Any

import uvicorn
from uvicorn.middleware.proxy_headers import ProxyHeadersMiddleware

from app.children import end_children
from app.logs import log_to_stderr
from app.main import create_app
from app.settings import Settings


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: it may resolve to anything


def is_loopback_network(address: str) -> bool:
    return ipaddress.ip_network(address, strict=False).is_loopback


def exposure_problems(settings: Settings, users_exist: bool) -> list[str]:
    """Why the service may not listen on a non-loopback address as configured (nothing on loopback)."""
    if is_loopback(settings.host):
        return []
    problems = []
    tls = bool(settings.ssl_certfile and settings.ssl_keyfile)
    if not tls and not settings.behind_proxy:
        problems.append(
            f"--host {settings.host} is reachable from the network: configure TLS (PAMLAB_SSL_CERTFILE and "
            "PAMLAB_SSL_KEYFILE) or, when a reverse proxy in front ends TLS, set PAMLAB_BEHIND_PROXY=1"
        )
    elif not tls and all(is_loopback_network(p) for p in settings.proxy_addresses):
        # plain HTTP on the network, for a proxy on this machine: anyone could go past the proxy (and their
        # password cross the network in the clear before any refusal)
        problems.append(
            f"--host {settings.host} with PAMLAB_BEHIND_PROXY=1 and a proxy on this machine: bind 127.0.0.1 "
            "(the default), where the proxy reaches the service; for a proxy on another machine, name its "
            "address in PAMLAB_PROXY_ADDRESSES"
        )
    if not settings.admin_password and not users_exist:
        problems.append(
            "no admin password is set: set PAMLAB_ADMIN_PASSWORD for the first start, "
            "or add the admin with `pamlab user add admin --role admin`"
        )
    return problems


class ProxyOnly:
    """Behind a reverse proxy (PAMLAB_BEHIND_PROXY=1): every request and WebSocket from a peer that is not
    one of PAMLAB_PROXY_ADDRESSES is refused (403) before the app sees it, so that nobody uses the plain-HTTP
    port past the proxy; the client address is the proxy's X-Forwarded-For, trusted from those peers only."""

    def __init__(self, app: Any, proxies: list[str]) -> None:
        self.app: Any = ProxyHeadersMiddleware(app, trusted_hosts=proxies)
        self.proxies = [ipaddress.ip_network(p, strict=False) for p in proxies]

    def from_proxy(self, client: tuple[str, int] | None) -> bool:
        if client is None:
            return False
        try:
            peer = ipaddress.ip_address(client[0])
        except ValueError:
            return False
        if isinstance(peer, ipaddress.IPv6Address) and peer.ipv4_mapped is not None:
            peer = peer.ipv4_mapped
        return any(peer in network for network in self.proxies)

    async def __call__(
        self,
        scope: dict[str, Any],
        receive: Callable[[], Awaitable[dict[str, Any]]],
        send: Callable[[dict[str, Any]], Awaitable[None]],
    ) -> None:
        if scope["type"] not in ("http", "websocket") or self.from_proxy(scope.get("client")):
            await self.app(scope, receive, send)
            return
        if scope["type"] == "websocket":
            await receive()  # the handshake's connect
            await send({"type": "websocket.close", "code": 1008, "reason": "only through the proxy"})
            return
        body = json.dumps({"detail": "this service answers only through its reverse proxy"}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
        await send({"type": "http.response.start", "status": 403, "headers": headers})
        await send({"type": "http.response.body", "body": body})


def raise_priority(nice: int) -> str:
    """The web process ahead of a browser or a build on the rig PC: an e-stop waits in its event loop behind
    whatever else it serves. Set before any thread or child starts, so they all inherit it (Linux keeps a
    niceness per thread); the tuning cluster lowers its own again. Where this process may not, it says so."""
    current = os.getpriority(os.PRIO_PROCESS, 0)
    if nice >= current:
        return f"nice {current}"
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except PermissionError:
        return f"nice {current} (may not lower it to {nice})"
    return f"nice {nice}"


def serve(settings: Settings) -> None:
    # the web process's own log: state changes, faults, command outcomes and runs (INFO and up); only
    # pamlab's loggers, so the libraries' chatter stays at their own defaults
    log_to_stderr("web")
    logging.getLogger("pamlab").info("web process at %s", raise_priority(settings.web_nice))
    # The e-stop's request runs on the event loop, which shares the GIL with the telemetry pump, the
    # recorder, the threadpool's requests: a thread that wants the GIL waits this long before the holder is
    # asked to let go. Python's 5 ms was that much on an e-stop whenever one of them was computing.
    sys.setswitchinterval(settings.web_switch_interval_ms / 1e3)
    app: Any = create_app(settings)
    if settings.behind_proxy:
        app = ProxyOnly(app, settings.proxy_addresses)
    try:
        uvicorn.run(
            app,
            host=settings.host,
            port=settings.port,
            log_level="warning",
            ws_ping_interval=10.0,
            ws_ping_timeout=10.0,
            ssl_keyfile=str(settings.ssl_keyfile) if settings.ssl_keyfile else None,
            ssl_certfile=str(settings.ssl_certfile) if settings.ssl_certfile else None,
            proxy_headers=False,  # behind a proxy, ProxyOnly reads its headers, from the proxy's addresses only
        )
    finally:
        # a failed start, or a stop that left a child: multiprocessing's exit handler would wait for it
        # without a limit (app/children.py)
        killed = end_children()
        if killed:
            print(f"pamlab: killed {', '.join(killed)}: it did not stop", file=sys.stderr, flush=True)
