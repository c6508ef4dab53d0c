from collections.abc import Iterator

import pytest

from tests.app.rig.emulator_process import EmulatorProcess, start_emulator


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
