"""The long schemathesis run: all checks, as admin and as viewer, against a fresh `pamlab serve`.

    python bench/fuzz_api.py [--examples 500] [--scenarios 200] [--seed N]

The CI test (tests/app/test_fuzz.py) runs the same with 30 examples per operation and 20 linked sequences;
here the default gives about 20 000 cases per role. Prints the cases by status, the count of 5xx and of
check failures (the first few in full), and exits 1 on any.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.app.conftest import start_server, stop_server
from tests.app.fuzz import Tally, fuzz, fuzz_stateful


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--examples", type=int, default=500, help="per operation and per kind of data")
    parser.add_argument("--scenarios", type=int, default=200, help="linked sequences of up to 10 calls")
    parser.add_argument("--seed", type=int, help="other cases than the fixed ones of the CI test")
    args = parser.parse_args()
    failed = False
    with tempfile.TemporaryDirectory() as folder:
        server = start_server(f"sqlite:///{folder}/pamlab.db", Path(folder) / "serve.log")
        try:
            admin = server.client(server.token())
            tokens = {"viewer": server.add_user(admin, "fuzz-viewer", "viewer"), "admin": server.token()}
            for role, token in tokens.items():  # the viewer first: the admin's run may delete users
                started = time.monotonic()
                tally = fuzz(server.url, token, args.examples, args.seed)
                stateful = fuzz_stateful(server.url, token, args.scenarios)
                total = Tally(tally.cases + stateful.cases, tally.by_status + stateful.by_status)
                total.failures = tally.failures + stateful.failures
                total.ended_early = stateful.ended_early
                print(f"{role}: {total.summary()} in {time.monotonic() - started:.0f} s", flush=True)
                for failure in total.failures[:3]:
                    print(failure, "\n")
                failed |= total.server_errors > 0 or bool(total.failures)
        finally:
            stop_server(server)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
