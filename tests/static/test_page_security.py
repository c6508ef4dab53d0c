"""The panel and /docs under their Content-Security-Policy in headless Chromium: nothing refused, nothing
loaded from elsewhere; the Tuning view shows the server's strings as text, never as markup."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, Page, Route, expect

from app.middleware import PAGE_CSP
from tests.app.conftest import Server, free_port, start_server, stop_server
from tests.static.test_panel import OPEN_PAGES, browser, close_pages  # noqa: F401 - the fixtures

# every violation the page sees, from its first script on
RECORD_VIOLATIONS = """
window.cspViolations = [];
document.addEventListener("securitypolicyviolation",
  (e) => window.cspViolations.push(`${e.violatedDirective} ${e.blockedURI} ${e.sourceFile}:${e.lineNumber}`));
"""
MARKUP = '<img src="x" data-testid="injected"><b data-testid="injected">bold</b>'


@pytest.fixture(scope="module")
def csp_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("csp")
    srv = start_server(f"sqlite:///{tmp / 'pamlab.db'}", tmp / "serve.log", viser_port=free_port())
    srv.add_user(srv.client(srv.token()), "olga", "operator")
    yield srv
    stop_server(srv)


def _page(browser: Browser, server: Server) -> tuple[Page, list[str], list[str]]:  # noqa: F811
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    OPEN_PAGES.append(page)
    page.add_init_script(RECORD_VIOLATIONS)
    errors: list[str] = []
    elsewhere: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.on("request", lambda r: None if r.url.startswith((server.url, "data:", "blob:")) else elsewhere.append(r.url))
    return page, errors, elsewhere


def _sign_in(page: Page, server: Server) -> None:
    page.goto(server.url)
    page.fill("input[name=username]", "olga")
    page.fill("input[name=password]", "olga-password")
    page.click("#signin-form button")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=15_000)
    expect(page.get_by_test_id("link")).to_contain_text("live", timeout=10_000)  # the WebSocket


def test_the_panel_works_under_its_csp(browser: Browser, csp_server: Server):  # noqa: F811
    page, errors, elsewhere = _page(browser, csp_server)
    answer = page.goto(csp_server.url)
    assert answer is not None and answer.headers["content-security-policy"] == PAGE_CSP
    _sign_in(page, csp_server)
    # the controllers listed and the gains drawn: the modules ran (uPlot is one of them, no global)
    expect(page.get_by_test_id("active-controller")).not_to_be_empty(timeout=10_000)
    # the 3D view, framed (it starts paused where WebGL is drawn in software)
    if page.get_by_test_id("view3d").get_attribute("src") is None:
        page.click("[data-testid=view3d-toggle]")
    expect(page.get_by_test_id("view3d")).to_have_attribute("src", "/view3d/", timeout=5_000)
    page.wait_for_function(
        "() => { const d = document.querySelector('[data-testid=view3d]').contentDocument;"
        " return d && d.location.pathname.startsWith('/view3d') && d.readyState === 'complete'; }",
        timeout=15_000,
    )
    # the live plots draw (uPlot), and the Tuning view's plots (Plotly) load
    expect(page.locator(".uplot").first).to_be_visible(timeout=10_000)
    page.click("[data-testid=tab-tuning]")
    page.wait_for_function("typeof Plotly === 'object'")
    page.wait_for_timeout(500)  # the tab's first requests and style rules
    assert page.evaluate("window.cspViolations") == []
    assert errors == [] and elsewhere == []
    page.close()


def test_docs_come_from_the_service_and_run_under_its_csp(browser: Browser, csp_server: Server):  # noqa: F811
    page, errors, elsewhere = _page(browser, csp_server)
    answer = page.goto(f"{csp_server.url}/docs")
    assert answer is not None and "sha256-" in answer.headers["content-security-policy"]
    expect(page.locator(".swagger-ui .info .title")).to_contain_text("pamlab", timeout=15_000)
    expect(page.locator(".opblock-summary-path").first).to_be_visible()
    expect(page.get_by_text("/api/controller/gains").first).to_be_visible()
    assert page.evaluate("window.cspViolations") == []
    assert errors == [] and elsewhere == []
    page.close()


def test_the_tuning_view_shows_server_strings_as_text(browser: Browser, csp_server: Server):  # noqa: F811
    page, errors, _ = _page(browser, csp_server)
    job = {
        "id": 7,
        "status": f"failed{MARKUP}",
        "status_reason": f"worker said {MARKUP}",
        "kind": f"grid{MARKUP}",
        "controller": f"fuzzy{MARKUP}",
        "operator": "olga",
        "created_at": "2026-12-18T09:00:00Z",
        "started_at": None,
        "ended_at": "2026-12-18T09:00:01Z",
        "spec": {},
        "progress": {"points_done": 0, "points_total": 1, "rate_points_s": None, "eta_s": None, "elapsed_s": None},
        "result": None,
    }

    # the server never says such things (its values are checked); the page must not trust that it never will
    def jobs(route: Route) -> None:
        route.fulfill(json={"total": 1, "jobs": [job]})

    def one_job(route: Route) -> None:
        route.fulfill(json=job)

    page.route("**/api/tuning?limit=10", jobs)
    page.route("**/api/tuning/7", one_job)
    _sign_in(page, csp_server)
    page.click("[data-testid=tab-tuning]")
    row = page.locator("#tune-jobs tr[data-job='7']")
    expect(row).to_contain_text(f"fuzzy{MARKUP}", timeout=10_000)
    row.click()
    expect(page.get_by_test_id("tune-best")).to_contain_text(f"worker said {MARKUP}", timeout=10_000)
    expect(page.get_by_test_id("injected")).to_have_count(0)
    assert errors == []
    page.close()
