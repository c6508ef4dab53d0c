"""Shared fixtures, and the test tiers (markers server, browser, timing; see README.md "Test it").

The `server` and `browser` markers are given here from what a test uses, so that a new test lands in its
tier without anyone remembering to mark it: `browser` for everything under tests/static/ (Chromium),
`server` for a test that starts processes (a `pamlab serve`, the control process, the rig emulator, a
tuning cluster, any subprocess). `timing` is marked by hand on the tests whose outcome depends on how
promptly processes are scheduled.
"""

import math
from pathlib import Path

import pytest

from pamcore.plant import default_plant, nominal_model


@pytest.fixture(scope="session")
def model():
    return nominal_model()


@pytest.fixture(scope="session")
def plant():
    return default_plant()


def deg(x: float) -> float:
    return math.radians(x)


TESTS = Path(__file__).resolve().parent
# names whose presence in a test module's globals means its tests start processes
PROCESS_STARTERS = frozenset({"start_server", "subprocess", "ControlClient", "multiprocessing", "ModbusTcpClient"})
PROCESS_FIXTURES = frozenset({"server", "served", "emulator", "cluster"})


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(str(item.path)).resolve()
        if TESTS / "static" in path.parents:
            item.add_marker(pytest.mark.browser)
            item.add_marker(pytest.mark.server)
            continue
        module = getattr(item, "module", None)
        starts = module is not None and not PROCESS_STARTERS.isdisjoint(vars(module))
        if starts or not PROCESS_FIXTURES.isdisjoint(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.server)
