"""Every answer the panel gets, beyond tests/static/test_run_tools.py's pass over its tabs: the run pages of
a completed run with its twin residual, of a stopped one without, of a replay; the history filtered; the
live view right after a reload during a run; as viewer, operator and admin, every response under 400
(issue 24: "one 422 per page load"). And the record of the answers itself (Answers): an answer that comes
while the test waits for the page to settle is seen. Playwright's sync API hands events to their handlers
only inside its own calls, so a wait that only slept left such an answer "open" for as long as it waited:
the GET /api/tuning/schedules and /api/models that issue 24's note saw open past 30 s (and 120 s) had been
answered by the service in about 10 ms (the browser's own timestamps)."""

# ruff: noqa: F811 - the browser fixture, imported from test_panel.py, is every test's argument

from __future__ import annotations

import threading
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import httpx
import pytest
from playwright.sync_api import Browser, Page, expect

from tests.app.conftest import Server, free_port, start_server, stop_server
from tests.static.test_panel import OPEN_PAGES, browser, close_pages  # noqa: F401 - the fixtures
from tests.static.test_run_tools import Answers
from tests.support.wait import wait_for

SLOW_S = 0.5  # the slow answer's delay: the test is waiting for the page to settle by then
USERS = {"vera": "viewer", "olga": "operator", "ada": "admin"}
# 9 s, 10 -> 30 deg: admitted for ff+fuzzy at 23 kg, and it completes (a stopped run gets no twin residual);
# from where a stopped run left the arm, a positioning ramp first
SHORT = {"kind": "lift-hold-return", "hold_angle_deg": 30, "rest_s": 1, "lift_s": 3, "hold_s": 1, "return_s": 3}
SHORT_RUN = {
    "payload_kg": 23,
    "controller": "ff+fuzzy",
    "position_rate_deg_s": 10,
    "trajectory": {**SHORT, "final_rest_s": 1},
}
LONG_RUN = {**SHORT_RUN, "trajectory": {**SHORT, "hold_s": 60, "final_rest_s": 1}}  # stopped mid-hold


class _Slow(BaseHTTPRequestHandler):
    def do_GET(self) -> None:  # http.server calls it by this name
        if self.path == "/slow":
            threading.Event().wait(SLOW_S)  # the answer comes once the test is in its wait
        body = b"<!doctype html><title>answers</title>" if self.path == "/" else b"{}"
        self.send_response(200)
        self.send_header("content-type", "text/html" if self.path == "/" else "application/json")
        self.send_header("content-length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *_args: object) -> None:
        pass


@pytest.fixture
def slow_site() -> Iterator[str]:
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Slow)
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def test_an_answer_that_comes_while_the_test_waits_is_seen(browser: Browser, slow_site: str):
    page = browser.new_page()
    OPEN_PAGES.append(page)
    page.goto(slow_site)
    answers = Answers(page)
    with page.expect_request(f"{slow_site}/slow"):
        page.evaluate("() => { fetch('/slow'); }")
    assert [r.url for r in answers.open] == [f"{slow_site}/slow"]  # asked, not yet answered
    answers.settled(timeout_s=10 * SLOW_S + 5.0)
    assert answers.open == set() and answers.bad == []


def _ended(client: httpx.Client, run_id: int) -> dict:
    return wait_for(
        lambda: (r := client.get(f"/api/runs/{run_id}").json())["status"] not in ("pending", "running") and r, 60.0, 0.2
    )


def _start(client: httpx.Client, run: dict) -> int:
    """A run started and a second into it (a twin needs 100 samples: a stopped run has one then)."""
    client.post("/api/reset")
    created = client.post("/api/runs", json=run)
    assert created.status_code == 201, created.text
    run_id = int(created.json()["id"])

    def a_second_in() -> bool:
        started = client.get(f"/api/runs/{run_id}").json()["started_at"]
        return started is not None and datetime.now(UTC) - datetime.fromisoformat(started) >= timedelta(seconds=1)

    wait_for(a_second_in, 15.0, 0.1)
    return run_id


@pytest.fixture(scope="module")
def answered(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, dict[str, int]]]:
    """A served panel with a completed run (its twin residual computed), a stopped one and a replay."""
    tmp = tmp_path_factory.mktemp("answers")
    srv = start_server(f"sqlite:///{tmp / 'pamlab.db'}", tmp / "serve.log", viser_port=free_port())
    admin = srv.client(srv.token())
    for name, role in USERS.items():
        srv.add_user(admin, name, role)
    completed = _ended(admin, _start(admin, SHORT_RUN))
    assert completed["status"] == "completed", completed
    stopped = _start(admin, LONG_RUN)
    admin.post(f"/api/runs/{stopped}/stop")
    _ended(admin, stopped)
    admin.post("/api/reset")
    replay = admin.post(
        f"/api/runs/{completed['id']}/replay", json={"controller": "ff+pid", "model": {"name": "rig-like"}}
    )
    assert replay.status_code == 201, replay.text
    # the service's own thread computes the completed run's residual
    wait_for(lambda: admin.get(f"/api/runs/{completed['id']}").json().get("twin_residual_deg") is not None, 60.0, 0.2)
    yield srv, {"completed": completed["id"], "stopped": stopped, "replay": int(replay.json()["id"])}
    stop_server(srv)


def _open_run(page: Page, run_id: int) -> None:
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{run_id}']").click()
    expect(page.get_by_test_id("run-title")).to_contain_text(f"Run {run_id} ", timeout=10_000)
    expect(page.get_by_test_id("run-twin-note")).not_to_be_empty(timeout=60_000)


@pytest.mark.parametrize("user", list(USERS))
def test_no_run_page_filter_or_reload_mid_run_answers_an_error(
    browser: Browser, answered: tuple[Server, dict[str, int]], user: str
):
    srv, runs = answered
    page = browser.new_page(viewport={"width": 1280, "height": 720}, bypass_csp=True)
    OPEN_PAGES.append(page)
    answers = Answers(page)
    page.goto(srv.url)
    page.fill("input[name=username]", user)
    page.fill("input[name=password]", f"{user}-password")
    page.click("#signin-form button")
    expect(page.get_by_test_id("link")).to_contain_text("live", timeout=15_000)
    answers.settled()
    for kind, run_id in runs.items():
        _open_run(page, run_id)
        answers.settled()
        assert answers.bad == [], (kind, answers.bad)
    page.select_option("#filters select[name=controller]", "ff+fuzzy")
    page.select_option("#filters select[name=status]", "completed")
    page.fill("#filters input[name=payload_min_kg]", "20")
    page.fill("#filters input[name=payload_max_kg]", "30")
    with page.expect_response(lambda r: "/api/runs?" in r.url and "status=completed" in r.url):
        page.click("#filters button[type=submit]")
    expect(page.locator("#runs tbody tr")).to_have_count(1)  # the completed run (the replay is ff+pid)
    answers.settled()
    admin = srv.client(srv.token())
    run_id = _start(admin, LONG_RUN)
    try:
        page.reload()  # signed in already: the panel starts from its stored token, and refills the run
        expect(page.get_by_test_id("state")).to_have_text("RUNNING", timeout=15_000)
        expect(page.get_by_test_id("live-events")).to_contain_text("run started", timeout=15_000)
        answers.settled()
    finally:
        admin.post(f"/api/runs/{run_id}/stop")
        _ended(admin, run_id)
        admin.post("/api/reset")
    assert answers.bad == [], answers.bad
