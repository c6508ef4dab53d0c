"""Sign-in timing: an unknown user name against a wrong password for a real one.

    python bench/bench_sign_in.py [--tries 100]

Starts `pamlab serve` on a free port with a temporary SQLite database and alternates failed sign-ins for
an unknown name and for `admin`, each from its own loopback address so that no back-off cuts one short.
Prints the median and p90 of each and their ratio (goal: within 20 %). A figure of this one run, on
whatever else the machine is doing.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.app.conftest import start_server, stop_server


def attempt(url: str, username: str, address: str) -> float:
    with httpx.Client(base_url=url, transport=httpx.HTTPTransport(local_address=address), timeout=30) as client:
        started = time.perf_counter()
        answer = client.post("/api/auth/token", data={"username": username, "password": "not-the-password"})
        elapsed = time.perf_counter() - started
    assert answer.status_code == 401, answer.text
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tries", type=int, default=100, help="of each kind")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        server = start_server(f"sqlite:///{folder}/pamlab.db", Path(folder) / "serve.log")
        try:
            unknown, wrong = [], []
            for i in range(args.tries):
                address = f"127.{1 + i // 250}.{i % 250}"
                unknown.append(attempt(server.url, f"nobody-{i}", f"{address}.1"))
                wrong.append(attempt(server.url, "admin", f"{address}.2"))
        finally:
            stop_server(server)

    def describe(times: list[float]) -> str:
        p90 = statistics.quantiles(times, n=10)[-1]
        return f"median {statistics.median(times) * 1e3:.1f} ms, p90 {p90 * 1e3:.1f} ms"

    ratio = statistics.median(unknown) / statistics.median(wrong)
    print(f"unknown user:   {describe(unknown)}")
    print(f"wrong password: {describe(wrong)}")
    print(f"ratio of medians {ratio:.3f} (goal 0.8-1.2): {'ok' if 0.8 <= ratio <= 1.2 else 'NOT MET'}")


if __name__ == "__main__":
    main()
