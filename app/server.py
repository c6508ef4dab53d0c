"""`pamlab serve`: the web process (uvicorn + FastAPI), which starts the control process and the database."""

from __future__ import annotations

import ipaddress

import uvicorn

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


def exposure_problems(settings: Settings, users_exist: bool) -> list[str]:
    """Why the service may not listen on a non-loopback address as configured (nothing on loopback)."""
    if is_loopback(settings.host):
        return []
    problems = []
    if not (settings.ssl_certfile and settings.ssl_keyfile) and not settings.behind_proxy:
        problems.append(
            f"--host {settings.host} is reachable from the network: configure TLS (PAMLAB_SSL_CERTFILE and "
            "PAMLAB_SSL_KEYFILE) or, when a reverse proxy in front ends TLS, set PAMLAB_BEHIND_PROXY=1"
        )
    if not settings.admin_password and not users_exist:
        problems.append(
            "no admin password is set: set PAMLAB_ADMIN_PASSWORD for the first start, "
            "or add the admin with `pamlab user add admin --role admin`"
        )
    return problems


def serve(settings: Settings) -> None:
    # the web process's own log: state changes, faults, command outcomes and runs (INFO and up); only
    # pamlab's loggers, so the libraries' chatter stays at their own defaults
    log_to_stderr("web")
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="warning",
        ws_ping_interval=10.0,
        ws_ping_timeout=10.0,
        ssl_keyfile=str(settings.ssl_keyfile) if settings.ssl_keyfile else None,
        ssl_certfile=str(settings.ssl_certfile) if settings.ssl_certfile else None,
        proxy_headers=settings.behind_proxy,  # the client address (for sign-in throttling) from the proxy
    )
