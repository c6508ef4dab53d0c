"""The operator panel in headless Chromium (Debian's), driven by Playwright, against a real pamlab serve.

Screenshots go to reports/screenshots/ (see the README).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect, sync_playwright

from tests.app.conftest import Server, free_port, start_server, stop_server

CHROMIUM = os.environ.get("PAMLAB_CHROMIUM", "/usr/bin/chromium")
SHOTS = Path(__file__).resolve().parents[2] / "reports" / "screenshots"
ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-quic",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
]


@pytest.fixture(scope="module")
def panel_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("panel")
    srv = start_server(f"sqlite:///{tmp / 'pamlab.db'}", tmp / "serve.log", viser_port=free_port())
    admin = srv.client(srv.token())
    srv.add_user(admin, "olga", "operator")
    srv.add_user(admin, "vera", "viewer")
    yield srv
    stop_server(srv)


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"Chromium not found at {CHROMIUM}: apt-get install chromium (the test command does)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def sign_in(browser: Browser, server: Server, user: str) -> Page:
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.goto(server.url)
    page.fill("input[name=username]", user)
    page.fill("input[name=password]", f"{user}-password")
    page.click("#signin-form button")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=15_000)
    return page


def samples_seen(page: Page) -> int:
    return int(page.evaluate("pamlab.samplesSeen"))


def test_operator_runs_tunes_stops_and_reviews(browser: Browser, panel_server: Server):
    SHOTS.mkdir(parents=True, exist_ok=True)
    page = sign_in(browser, panel_server, "olga")
    # an invalid value is refused in the form with the API's reason, and nothing starts
    page.fill("input[name=hold_angle_deg]", "120")
    expect(page.get_by_test_id("run-error")).to_contain_text("hold_angle_deg", timeout=5_000)
    page.click("[data-testid=start]")
    expect(page.get_by_test_id("run-error")).to_contain_text("less than or equal to 100")
    expect(page.get_by_test_id("state")).to_have_text("IDLE")
    page.fill("input[name=hold_angle_deg]", "80")
    page.fill("[data-testid=payload]", "23")
    page.select_option("[data-testid=run-controller]", "ff+fuzzy")
    page.click("[data-testid=start]")
    expect(page.get_by_test_id("run-error")).to_contain_text("started")
    expect(page.get_by_test_id("state")).to_have_text("RUNNING", timeout=5_000)

    # the live angle plot advances
    before = samples_seen(page)
    angle_points = page.evaluate("live.t.length")
    time.sleep(2.0)
    assert samples_seen(page) - before > 60  # about 50 Hz
    assert page.evaluate("live.t.length") > angle_points

    # the 3D view loads in its frame
    page.wait_for_function("document.querySelector('#view3d').src.length > 0", timeout=10_000)
    frame = page.frame_locator("#view3d")
    expect(frame.locator("canvas").first).to_be_attached(timeout=30_000)

    # change a gain and see it applied
    page.fill("[data-testid=gain-k_m]", "1")
    page.dispatch_event("[data-testid=gain-k_m]", "change")
    expect(page.get_by_test_id("applied-k_m")).to_contain_text("pending 1")
    page.click("[data-testid=apply-gains]")
    expect(page.get_by_test_id("applied-k_m")).to_have_text("applied 1", timeout=5_000)
    time.sleep(5.0)  # well into the lift for the picture
    page.screenshot(path=str(SHOTS / "panel-running.png"), full_page=True)

    # STOP, from the keyboard as well as the button
    page.keyboard.press("Escape")
    expect(page.get_by_test_id("state")).to_have_text("ESTOP", timeout=3_000)
    page.screenshot(path=str(SHOTS / "panel-estop.png"))
    page.click("[data-testid=reset]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)

    # the WebSocket drops and comes back: the panel says so, and resumes
    page.evaluate("pamlab.ws.close()")
    expect(page.get_by_test_id("link")).to_contain_text("reconnecting", timeout=2_000)
    expect(page.get_by_test_id("link")).to_contain_text("live", timeout=10_000)
    resumed = samples_seen(page)
    time.sleep(1.0)
    assert samples_seen(page) > resumed

    # history: the run, its metrics and the gain change
    page.click("#tabs button[data-view=history]")
    row = page.locator("#runs tbody tr").first
    expect(row).to_contain_text("ff+fuzzy", timeout=10_000)
    expect(row).to_contain_text("stopped")
    row.click()
    expect(page.get_by_test_id("run-metrics")).to_contain_text("lift", timeout=10_000)
    expect(page.get_by_test_id("run-events")).to_contain_text("k_m 0.5→1")
    expect(page.get_by_test_id("run-events")).to_contain_text("olga")
    page.screenshot(path=str(SHOTS / "run-history.png"), full_page=True)
    page.close()


def test_a_viewer_watches_and_may_stop_but_not_operate(browser: Browser, panel_server: Server):
    page = sign_in(browser, panel_server, "vera")
    start = page.get_by_test_id("start")
    expect(start).to_be_disabled()
    assert "viewer" in (start.get_attribute("title") or "")
    expect(page.get_by_test_id("apply-gains")).to_be_disabled()
    expect(page.get_by_test_id("gain-k_m")).to_be_disabled()
    expect(page.get_by_test_id("reset")).to_be_disabled()
    expect(page.get_by_test_id("stop")).to_be_enabled()
    page.click("[data-testid=stop]")
    expect(page.get_by_test_id("state")).to_have_text("ESTOP", timeout=3_000)
    admin = panel_server.client(panel_server.token())
    assert admin.post("/api/reset").status_code == 200
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)
    page.close()
