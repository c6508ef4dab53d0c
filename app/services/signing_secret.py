"""The token-signing key: made, written to its file, checked."""

from __future__ import annotations

import os
import secrets
from pathlib import Path

MIN_SECRET_CHARS = 32


def new_secret() -> str:
    return secrets.token_urlsafe(48)


def write_secret_file(path: Path) -> None:
    """A new key, readable by its owner only, replacing the file in one step."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".new")
    fd = os.open(partial, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(new_secret() + "\n")
    os.replace(partial, path)


def checked_secret(value: str, source: str) -> str:
    if len(value) < MIN_SECRET_CHARS:
        raise ValueError(f"{source}: the signing key needs at least {MIN_SECRET_CHARS} characters")
    return value
