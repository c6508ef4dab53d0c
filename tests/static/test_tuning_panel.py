"""The panel's Tuning view in headless Chromium: start a sweep, watch its progress, see the contour maps,
apply the best gains. Screenshot in reports/screenshots/tuning.png."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, expect

from tests.app.conftest import Server, start_server, stop_server
from tests.static.test_panel import SHOTS, browser, close_pages, sign_in  # noqa: F401 - the fixtures


@pytest.fixture(scope="module")
def tuning_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("tuning-panel")
    mp = pytest.MonkeyPatch()
    mp.setenv("PAMLAB_DASK_WORKERS", "2")
    srv = start_server(f"sqlite:///{tmp / 'pamlab.db'}", tmp / "serve.log", tuning_cluster=True)
    mp.undo()
    admin = srv.client(srv.token())
    srv.add_user(admin, "olga", "operator")
    yield srv
    stop_server(srv)


def test_a_sweep_from_the_panel(browser: Browser, tuning_server: Server):  # noqa: F811
    SHOTS.mkdir(parents=True, exist_ok=True)
    page = sign_in(browser, tuning_server, "olga")
    page.click("[data-testid=tab-tuning]")
    expect(page.locator("#tuning")).to_be_visible()
    # a bad range is refused with the API's reason, and nothing is queued
    page.fill("input[name=hi1]", "9")
    page.click("[data-testid=tune-start]")
    expect(page.get_by_test_id("tune-error")).to_contain_text("own bounds", timeout=5_000)
    page.fill("input[name=hi1]", "2.0")
    page.fill("input[name=n0]", "5")
    page.fill("input[name=n1]", "5")
    page.click("[data-testid=tune-start]")
    expect(page.get_by_test_id("tune-progress")).to_contain_text("completed", timeout=120_000)
    expect(page.get_by_test_id("tune-progress")).to_contain_text("25 / 25 points")
    expect(page.locator("#tune-maps .js-plotly-plot")).to_have_count(3)
    expect(page.locator("#map-j .contour")).to_have_count(1)
    expect(page.get_by_test_id("tune-best")).to_contain_text("23 kg")
    expect(page.locator("#tune-responses.js-plotly-plot")).to_have_count(1, timeout=30_000)
    expect(page.locator("#tune-responses")).to_contain_text("best omega")
    page.screenshot(path=str(SHOTS / "tuning.png"), full_page=True)
    page.click("[data-testid=tune-apply]")
    # the sweep tuned fuzzy while another controller is live: the switch is said and confirmed first
    expect(page.locator("#tune-confirm-text")).to_contain_text("to fuzzy", timeout=10_000)
    page.click("[data-testid=tune-confirm-yes]")
    expect(page.get_by_test_id("tune-applied")).to_contain_text("to fuzzy at tick", timeout=10_000)
    client = tuning_server.client(tuning_server.token())
    status = client.get("/api/status").json()
    job = client.get("/api/tuning").json()["jobs"][0]
    best = job and client.get(f"/api/tuning/{job['id']}").json()["result"]["best_over_payloads"]["gains"]
    assert status["controller"] == "fuzzy"
    assert status["gains"]["g1"] == pytest.approx(best["g1"]) and status["gains"]["h"] == pytest.approx(best["h"])
    page.close()
