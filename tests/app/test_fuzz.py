"""schemathesis, all checks (positive data acceptance included), as viewer, operator and admin: no 5xx, no
answer outside its documented schema, no schema-valid request refused for what the schema says is valid."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import schemathesis

from tests.app.conftest import Server, start_server, stop_server
from tests.app.fuzz import fuzz

# every operation × valid and invalid data: about 1600 cases per role, a minute on 2 cores. (The linked
# sequences of bench/fuzz_api.py are left out here: what they can draw depends on the server's state, so
# they are not the same from run to run.)
EXAMPLES_PER_OPERATION = 30
MIN_CASES = 1000


@pytest.fixture(scope="module")
def fuzzed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("fuzz")
    srv = start_server(f"sqlite:///{folder / 'pamlab.db'}", folder / "serve.log", tuning_cluster=True)
    yield srv
    stop_server(srv)


@pytest.fixture(scope="module")
def drawn() -> list[schemathesis.Case]:
    """The cases, drawn by the first role's test and sent again as they are by the others': the draws are
    the same for every user (tests/app/fuzz.py), and drawing them was half of each role's minute."""
    return []


# the viewer and the operator first: the admin's run may delete users, they among them
@pytest.mark.parametrize("role", ["viewer", "operator", "admin"])
def test_no_5xx_and_every_answer_as_documented(fuzzed_server: Server, drawn: list[schemathesis.Case], role: str):
    admin = fuzzed_server.client(fuzzed_server.token())
    if role == "admin":
        token = admin.headers["Authorization"].split()[1]
    else:
        token = fuzzed_server.add_user(admin, f"fuzz-{role}", role)
    tally = fuzz(fuzzed_server.url, token, EXAMPLES_PER_OPERATION, cases=drawn)
    print(f"{role}: {tally.summary()}")
    assert tally.cases >= MIN_CASES, tally.summary()
    assert tally.server_errors == 0, (tally.summary(), Path(fuzzed_server.log).read_text()[-3000:])
    assert tally.failures == [], "\n\n".join(tally.failures[:5])
