"""A `pamlab serve` for a module of panel tests: SQLite, the 3D view on (or off), one signed-up user of each role
(the password is `NAME-password`, as tests/static/test_panel.py sign_in types it)."""

from __future__ import annotations

from collections.abc import Iterator

import httpx
import pytest

from tests.app.conftest import Server, free_port, start_server, stop_server

PANEL_USERS = {"olga": "operator", "vera": "viewer", "ada": "admin"}


def served_with_users(
    tmp_path_factory: pytest.TempPathFactory, name: str, users: dict[str, str] = PANEL_USERS, view3d: bool = True
) -> Iterator[Server]:
    """For a fixture to `yield from`: the service, stopped after the last test that uses it."""
    tmp = tmp_path_factory.mktemp(name)
    viser = {"viser_port": free_port()} if view3d else {}
    srv = start_server(f"sqlite:///{tmp / 'pamlab.db'}", tmp / "serve.log", **viser)
    try:
        admin = admin_client(srv)
        for user, role in users.items():
            srv.add_user(admin, user, role)
        yield srv
    finally:
        stop_server(srv)


def admin_client(server: Server) -> httpx.Client:
    """The built-in admin, signed in."""
    return server.client(server.token())
