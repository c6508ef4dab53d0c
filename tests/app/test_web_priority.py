"""The web process raises its own priority (the e-stop's path) where it may, before any thread starts."""

from __future__ import annotations

import subprocess
import sys

import pytest

from app.settings import Settings


def _in_a_child(code: str) -> str:
    # in a child: the niceness of this test's own process must not change
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    return done.stdout.strip()


def test_the_web_process_lowers_its_niceness_and_its_threads_inherit_it() -> None:
    out = _in_a_child(
        "import os, threading\n"
        "from app.server import raise_priority\n"
        "said = raise_priority(-3)\n"
        "seen = []\n"
        "t = threading.Thread(target=lambda: seen.append(os.getpriority(os.PRIO_PROCESS, 0)))\n"
        "t.start(); t.join()\n"
        "print(said, os.getpriority(os.PRIO_PROCESS, 0), seen[0])\n"
    )
    if "may not" in out:
        pytest.skip(f"this process may not lower its niceness: {out}")
    assert out == "nice -3 -3 -3"


def test_a_niceness_above_the_current_one_changes_nothing() -> None:
    assert _in_a_child("from app.server import raise_priority\nprint(raise_priority(19))") == "nice 0"


def test_the_setting_is_bounded() -> None:
    assert Settings().web_nice == -10
    with pytest.raises(ValueError):
        Settings(web_nice=-21)
