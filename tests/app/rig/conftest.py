import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from app.rig.emulator_process import EmulatorProcess, start_emulator


@pytest.fixture
def emulator(tmp_path) -> Iterator[EmulatorProcess]:
    """An emulator whose watchdog forgives a test process held up by a loaded machine (1 s, not 50 ms):
    the watchdog's own test starts one with the real timeout."""
    emu = start_emulator("--watchdog-ms", "1000", log=tmp_path / "emulator.log")
    yield emu
    emu.stop()


@pytest.fixture(autouse=True)
def runtime_dir(tmp_path, monkeypatch):
    """Rig locks of a test live and die with it."""
    path = tmp_path / "run"
    monkeypatch.setenv("PAMLAB_RUNTIME_DIR", str(path))
    return path


def wait_until(predicate: Callable[[], Any], timeout_s: float = 10.0, every_s: float = 0.002) -> Any:
    """The predicate's first truthy value; fails after timeout_s (generous: the machine is shared)."""
    give_up = time.monotonic() + timeout_s
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > give_up:
            raise AssertionError(f"not within {timeout_s} s")
        time.sleep(every_s)
