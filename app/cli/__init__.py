"""`pamlab` command line: statics, simulate, reproduce, tune, bench, identify, payload-holds, serve, user, secret,
rig-emulator.

One module a group of subcommands: app/cli/simulate.py (the model and simulation commands),
app/cli/service.py (serve, rig-emulator), app/cli/users.py (user, secret); app/cli/args.py holds the
argument types they share. Bad arguments print a message naming the argument and exit with code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

from app.cli import service, simulate, users
from app.cli.args import UsageError

__all__ = ["UsageError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pamlab", description="PAM heavy-lift arm: control, simulation, tuning")
    sub = parser.add_subparsers(dest="command", required=True)
    simulate.add_parsers(sub)
    service.add_parsers(sub)
    users.add_parsers(sub)
    return parser


def _fail(message: str) -> NoReturn:
    print(f"pamlab: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def main(argv: Sequence[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.handler(args)
    except UsageError as exc:
        _fail(str(exc))
