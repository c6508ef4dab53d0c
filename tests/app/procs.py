"""Processes and sockets as Linux's /proc shows them, for the start-up and shut-down tests: which processes
carry a test's marker in their environment (children inherit it, also those whose parent died), and which
TCP ports they listen on."""

from __future__ import annotations

import contextlib
import os
import time
from pathlib import Path

MARK = "PAMLAB_TEST_MARK"


def marked(mark: str) -> dict[int, str]:
    """pid -> command line of every live process whose environment carries MARK=mark."""
    want = f"{MARK}={mark}".encode()
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            if want in (entry / "environ").read_bytes().split(b"\0") and _alive(entry):
                found[int(entry.name)] = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()[:120]
        except OSError:  # gone meanwhile, or not ours to read
            continue
    return found


def _alive(entry: Path) -> bool:
    state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
    return state != "Z"  # a zombie has ended; only its parent's wait is missing


def wait_gone(mark: str, seconds: float) -> dict[int, str]:
    """The marked processes still alive after waiting up to `seconds` for all of them to end."""
    deadline = time.monotonic() + seconds
    while (left := marked(mark)) and time.monotonic() < deadline:
        time.sleep(0.1)
    return left


def kill_marked(mark: str) -> None:
    """Clean-up after a failed test: nothing of it outlives the test."""
    for pid in marked(mark):
        with contextlib.suppress(OSError):
            os.kill(pid, 9)


def listening_ports(pids: list[int]) -> set[int]:
    """TCP ports (IPv4 and IPv6) on which any of the processes listens."""
    inodes = set()
    for pid in pids:
        try:
            for fd in Path(f"/proc/{pid}/fd").iterdir():
                try:
                    target = os.readlink(fd)
                except OSError:
                    continue
                if target.startswith("socket:["):
                    inodes.add(target[8:-1])
        except OSError:
            continue
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports
