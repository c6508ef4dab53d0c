"""`pamlab user add|set-password` and `pamlab secret rotate`: run where the database is."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from app.cli.args import UsageError


def user_service(database_url: str | None) -> Any:
    from app.db.engine import make_engine, migrate, session_factory
    from app.services.users import UserService
    from app.settings import Settings

    url = database_url or Settings().database_url
    migrate(url)
    return UserService(session_factory(make_engine(url)))


def _new_password(args: argparse.Namespace) -> str:
    import getpass
    import os

    if args.password_stdin:
        password = sys.stdin.readline()
    else:
        password = os.environ.get("PAMLAB_NEW_USER_PASSWORD") or getpass.getpass(f"password for {args.name}: ")
    password = password.strip()
    if len(password) < 8:
        raise UsageError("password: needs at least 8 characters")
    return password


def cmd_user_add(args: argparse.Namespace) -> None:
    from app.services.errors import Conflict

    password = _new_password(args)
    try:
        user_service(args.database_url).add(args.name, password, args.role)
    except Conflict as exc:
        raise UsageError(str(exc)) from None
    print(f"user {args.name} added with role {args.role}")


def cmd_user_set_password(args: argparse.Namespace) -> None:
    """Also the way back in when the admin password is lost: run where the database is."""
    from app.services.errors import NotFound

    password = _new_password(args)
    try:
        user_service(args.database_url).update(args.name, by="cli", password=password)
    except NotFound:
        raise UsageError(f"no user {args.name!r}") from None
    print(f"password of {args.name} changed")


def cmd_secret_rotate(args: argparse.Namespace) -> None:
    from app.services.signing_secret import write_secret_file
    from app.settings import Settings

    settings = Settings()
    if settings.secret_key:
        raise UsageError("PAMLAB_SECRET_KEY is set: the key is yours to change there")
    key_file = Path(args.key_file) if args.key_file else settings.secret_key_file
    if key_file is not None:
        write_secret_file(key_file)
        print(f"new signing key written to {key_file}; restart the service: every token signed before is refused")
        return
    user_service(args.database_url).rotate_secret()
    print("new signing key in the database; restart the service: every token signed before is refused")


def add_parsers(sub: Any) -> None:
    us = sub.add_parser("user", help="manage users")
    us_sub = us.add_subparsers(dest="user_command", required=True)
    ua = us_sub.add_parser("add", help="add a user (password from the prompt, stdin or PAMLAB_NEW_USER_PASSWORD)")
    ua.add_argument("name")
    ua.add_argument("--role", choices=("viewer", "operator", "admin"), required=True)
    ua.add_argument("--database-url")
    ua.add_argument("--password-stdin", action="store_true")
    ua.set_defaults(handler=cmd_user_add)
    up = us_sub.add_parser(
        "set-password",
        help="set a user's password (password from the prompt, stdin or PAMLAB_NEW_USER_PASSWORD); "
        "run where the database is, also when the admin password is lost",
    )
    up.add_argument("name")
    up.add_argument("--database-url")
    up.add_argument("--password-stdin", action="store_true")
    up.set_defaults(handler=cmd_user_set_password)

    se = sub.add_parser("secret", help="the token-signing key")
    se_sub = se.add_subparsers(dest="secret_command", required=True)
    sr = se_sub.add_parser("rotate", help="a new signing key (in PAMLAB_SECRET_KEY_FILE, or the database)")
    sr.add_argument("--database-url")
    sr.add_argument("--key-file", help="write the key here (default PAMLAB_SECRET_KEY_FILE)")
    sr.set_defaults(handler=cmd_secret_rotate)
