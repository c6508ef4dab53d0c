"""Exclusive ownership of a rig: one control process drives a given rig address at a time.

The lock is an flock() on a file under the runtime directory, named by the rig's address and held by the
control process itself for as long as it lives. The kernel drops it when that process exits however it
exits, so a crashed service frees the rig, while an orphaned control process (its web process killed)
still holds it and a new `pamlab serve` is refused. The file says who holds it: pid, host, start time
and command line, for the refusal's message.

The file is never deleted: unlinking a lock file lets two processes each lock a different inode under the
same name. flock() is local to this machine; a controller on another machine is the device's business
(its watchdog and, on a real PLC, a single-client setting).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import socket
import sys
import time
from pathlib import Path
from typing import Any

RUNTIME_DIR_ENV = "PAMLAB_RUNTIME_DIR"


class RigBusy(RuntimeError):
    """Another process drives this rig."""

    def __init__(self, address: str, holder: dict[str, Any]) -> None:
        self.address = address
        self.holder = holder
        super().__init__(f"rig {address} is already driven by {describe_holder(holder)}")


def describe_holder(holder: dict[str, Any]) -> str:
    if not holder:
        return "another process (it is still writing its name into the lock file)"
    started = holder.get("started")
    when = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(started)) if isinstance(started, int | float) else "?"
    return f"pid {holder.get('pid', '?')} on {holder.get('host', '?')} since {when} ({holder.get('command', '?')})"


def runtime_dir() -> Path:
    if explicit := os.environ.get(RUNTIME_DIR_ENV):
        return Path(explicit)
    if xdg := os.environ.get("XDG_RUNTIME_DIR"):
        return Path(xdg) / "pamlab"
    return Path(f"/tmp/pamlab-{os.getuid()}")


def canonical_address(address: str) -> str:
    """host:port with the host resolved to an IP, so 'localhost:502' and '127.0.0.1:502' are one rig."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit():
        raise ValueError(f"rig address {address!r} is not HOST:PORT")
    try:
        host = str(socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM)[0][4][0])
    except (socket.gaierror, IndexError):
        host = host.lower()
    return f"{host}:{port}"


class RigLock:
    def __init__(self, address: str, path: Path, fd: int) -> None:
        self.address = address
        self.path = path
        self._fd: int | None = fd

    @property
    def held(self) -> bool:
        return self._fd is not None

    def release(self) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
        os.close(fd)  # closing the last descriptor drops the flock

    def __enter__(self) -> RigLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


_held_here: dict[str, RigLock] = {}


def acquire_rig_lock(address: str) -> RigLock:
    """Take the rig at HOST:PORT for this process, or raise RigBusy naming the holder."""
    key = canonical_address(address)
    mine = _held_here.get(key)
    if mine is not None and mine.held:
        # flock would refuse this process too (a second descriptor), but say plainly who holds it
        raise RigBusy(key, _read_holder(mine.path) or {"pid": os.getpid()})
    directory = runtime_dir()
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = directory / f"rig-{re.sub(r'[^A-Za-z0-9_.-]', '_', key)}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise RigBusy(key, _read_holder(path)) from None
    holder = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "started": time.time(),
        "command": " ".join(sys.argv) or sys.executable,
        "address": key,
    }
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps(holder).encode(), 0)
    os.fsync(fd)
    lock = RigLock(key, path, fd)
    _held_here[key] = lock
    return lock


def check_rig_free(address: str) -> None:
    """RigBusy naming the holder if another process drives the rig now; the lock is not kept. The web
    process asks before the control process's warm-up (seconds), so that a second `pamlab serve` on a
    held rig is refused at once; the control process's acquire_rig_lock stays what decides."""
    lock = acquire_rig_lock(address)
    _held_here.pop(lock.address, None)
    lock.release()


def _read_holder(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
