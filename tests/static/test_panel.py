"""The operator panel in headless Chromium (Debian's), driven by Playwright, against a real pamlab serve.

Screenshots go to reports/screenshots/ (see the README).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, expect, sync_playwright

from tests.app.conftest import Server, start_server, stop_server
from tests.support.served import served_with_users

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
DESKTOP, SMALL_LAPTOP, PHONE = (1600, 1000), (1024, 768), (390, 844)
# the bound for the first Start after the service comes up (measured 0.11-0.16 s idle, 0.13 s beside a
# CI run); later Starts, and the gap, are bounded generously for a shared, loaded machine (later Starts up to
# 0.35 s seen under load); what the issue saw was 1.7 s and a 1.5-s straight segment
FIRST_START_TO_RUNNING_S = 0.3
START_TO_RUNNING_S = 1.0
LIVE_GAP_S = 0.5
# a short lift so a test reaches the hold in seconds: rest 1 s, lift 5 s to 60 deg, hold 20 s (in 4 s FF + fuzzy
# at 23 kg is predicted at 32.7 deg/s, a hair under the admission's 33: docs/admission.md)
SHORT_LIFT = {"rest_s": "1", "lift_s": "5", "hold_angle_deg": "60", "hold_s": "20"}


@pytest.fixture(scope="module")
def panel_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    yield from served_with_users(tmp_path_factory, "panel", {"olga": "operator", "vera": "viewer"})


@pytest.fixture(scope="module")
def browser() -> Iterator[Browser]:
    if not Path(CHROMIUM).exists():
        pytest.fail(f"Chromium not found at {CHROMIUM}: apt-get install chromium (the test command does)")
    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


OPEN_PAGES: list[Page] = []


@pytest.fixture(autouse=True)
def close_pages() -> Iterator[None]:
    """A test that fails leaves no page behind: its live plots would load the tests after it."""
    yield
    while OPEN_PAGES:
        page = OPEN_PAGES.pop()
        if not page.is_closed():
            page.close()


# The panel's modules share no globals; a test reads their state through the same module instances the page
# runs (an import of the same URL), put on `window` for the test's expressions only
EXPOSE = """async () => {
    window.pamlab = (await import('/js/state.js')).pamlab;
    window.live = (await import('/js/live.js')).live;
    window.webglInSoftware = (await import('/js/view3d.js')).webglInSoftware;
}"""


def expose(page: Page) -> None:
    page.evaluate(EXPOSE)


def new_page(browser: Browser, size: tuple[int, int] = DESKTOP) -> Page:
    """A page closed after the test, its script errors kept for no_page_errors."""
    # Playwright's wait_for_function polls by compiling its predicate in the page, which the panel's CSP
    # (no eval) refuses; the CSP itself is tested in test_page_security.py, on a page that keeps it
    page = browser.new_page(viewport={"width": size[0], "height": size[1]}, bypass_csp=True)
    page.set_default_navigation_timeout(90_000)  # a loaded 2-core machine: the page's modules take a while
    OPEN_PAGES.append(page)
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.errors = errors  # type: ignore[attr-defined]
    return page


def submit_sign_in(page: Page, server: Server, user: str) -> None:
    """The panel loaded and its sign-in form sent for `user` (password `NAME-password`)."""
    page.goto(server.url)
    expose(page)
    page.fill("input[name=username]", user)
    page.fill("input[name=password]", f"{user}-password")
    page.click("#signin-form button")


def sign_in(browser: Browser, server: Server, user: str, size: tuple[int, int] = DESKTOP) -> Page:
    """A page signed in as `user`, IDLE and live."""
    page = new_page(browser, size)
    submit_sign_in(page, server, user)
    try:
        expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=15_000)
    except AssertionError as exc:  # say why: a loaded machine can trip the loop (overruns, heartbeat)
        raise AssertionError(f"not IDLE at sign-in: {page.get_by_test_id('banner').inner_text()}") from exc
    expect(page.get_by_test_id("link")).to_contain_text("live", timeout=10_000)
    page.wait_for_function("pamlab.sessionId !== null && Object.keys(pamlab.controllers).length > 0")
    return page


def no_page_errors(page: Page) -> None:
    assert page.errors == [], page.errors  # type: ignore[attr-defined]


def start_to_running_s(page: Page) -> float:
    """Seconds from the click on Start to RUNNING in the header, timed in the page."""
    return page.evaluate(
        """() => new Promise((resolve, reject) => {
            const state = document.querySelector('[data-testid=state]');
            const t0 = performance.now();
            const seen = new MutationObserver(() => {
                if (state.textContent === 'RUNNING') { seen.disconnect(); resolve((performance.now() - t0) / 1000); }
            });
            seen.observe(state, { childList: true, characterData: true, subtree: true });
            document.querySelector('[data-testid=start]').click();
            setTimeout(() => reject(new Error('not RUNNING within 5 s: ' + state.textContent)), 5000);
        })"""
    )


def largest_live_gap_s(page: Page, run_id: int, first_s: float) -> float:
    """The longest gap between live samples from a second before a run's start (the Start request) to `first_s`
    after it: a stalled web process draws a straight line there."""
    return page.evaluate(
        """([id, first]) => {
            const run = pamlab.run;
            const t = live.t.filter((x) => x >= run.startT - 1 && x <= run.startT + first);
            let gap = 0;
            for (let i = 1; i < t.length; i++) gap = Math.max(gap, t[i] - t[i - 1]);
            return run.id === id && t.length > 10 ? gap : 99;
        }""",
        [run_id, first_s],
    )


def click_start(page: Page) -> None:
    page.click("[data-testid=start]")
    try:
        expect(page.get_by_test_id("state")).to_have_text("RUNNING", timeout=5_000)
    except AssertionError as exc:
        raise AssertionError(f"not started: {page.get_by_test_id('run-error').inner_text()}") from exc


def stop_reset(page: Page) -> None:
    page.click("[data-testid=run-stop]")
    expect(page.get_by_test_id("state")).to_have_text("HOLD", timeout=5_000)
    page.click("[data-testid=banner-reset]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)


def current_run(page: Page) -> int:
    page.wait_for_function("pamlab.run && pamlab.run.endT === null", timeout=5_000)
    return int(page.evaluate("pamlab.run.id"))


def test_the_first_start_after_serve_comes_up_is_prompt(browser: Browser, tmp_path: Path):
    srv = start_server(f"sqlite:///{tmp_path / 'pamlab.db'}", tmp_path / "serve.log")
    try:
        srv.add_user(srv.client(srv.token()), "olga", "operator")
        page = sign_in(browser, srv, "olga")
        page.wait_for_timeout(1500)  # the preview and presets loaded, as an operator would find the panel
        times, gaps = [], []
        for _ in range(3):
            times.append(start_to_running_s(page))
            run_id = current_run(page)
            page.wait_for_timeout(1200)
            gaps.append(largest_live_gap_s(page, run_id, 1.0))
            stop_reset(page)
        print(f"Start -> RUNNING: {', '.join(f'{t:.3f}' for t in times)} s; largest live gap {max(gaps):.3f} s")
        assert times[0] <= FIRST_START_TO_RUNNING_S, times
        assert max(times) <= START_TO_RUNNING_S, times
        assert max(gaps) < LIVE_GAP_S, gaps  # 50-Hz samples: no stall drawn as a straight segment
        no_page_errors(page)
        page.close()
    finally:
        stop_server(srv)


@pytest.mark.parametrize("size", [DESKTOP, SMALL_LAPTOP, PHONE], ids=lambda s: f"{s[0]}x{s[1]}")
def test_stop_and_state_are_on_screen_at_every_width(browser: Browser, panel_server: Server, size: tuple[int, int]):
    page = sign_in(browser, panel_server, "olga", size)
    name = f"{size[0]}x{size[1]}"
    page.wait_for_timeout(1500)
    page.screenshot(path=str(SHOTS / f"panel-{name}.png"))

    def check_view(where: str) -> None:
        overflow = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
        assert overflow <= 0, f"{where}: scrolls sideways by {overflow} px"
        for scroll in ("0", "document.documentElement.scrollHeight"):
            page.evaluate(f"window.scrollTo(0, {scroll})")
            for test_id in ("stop", "state"):
                box = page.get_by_test_id(test_id).bounding_box()
                assert box is not None
                assert box["x"] >= 0 and box["y"] >= 0, (where, test_id, box)
                assert box["x"] + box["width"] <= size[0] and box["y"] + box["height"] <= size[1], (where, test_id, box)
            # nothing covers STOP: the point at its centre is STOP
            assert page.evaluate(
                """() => { const b = document.querySelector('[data-testid=stop]'); const r = b.getBoundingClientRect();
                           return document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2) === b; }"""
            ), where
            page.get_by_test_id("stop").click(trial=True)

    check_view("control")
    header = page.locator("#bar").bounding_box()
    assert header is not None and header["height"] <= 80, header  # every readout in it, at every width
    heights = page.evaluate("Object.values(pamlab.plots).map((p) => p.bbox.height / devicePixelRatio)")
    assert min(heights) >= 160, heights  # px of data in each live plot
    if size == DESKTOP:
        page.evaluate("window.scrollTo(0, 0)")
        view = page.locator(".area-view").bounding_box()
        assert view is not None and view["y"] + view["height"] <= size[1], view  # the 3D view without scrolling
    if size == PHONE:
        page.evaluate("window.scrollTo(0, document.documentElement.scrollHeight / 2)")
        page.screenshot(path=str(SHOTS / f"panel-{name}-scrolled.png"))
        page.get_by_test_id("stop").click()  # scrolled to the plots, STOP works
        expect(page.get_by_test_id("state")).to_have_text("ESTOP", timeout=3_000)
        expect(page.get_by_test_id("banner")).to_be_visible()
        page.screenshot(path=str(SHOTS / f"panel-{name}-estop.png"))
        page.click("[data-testid=banner-reset]")
        expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)

    page.click("#tabs button[data-view=history]")
    page.wait_for_timeout(500)
    check_view("history")
    no_page_errors(page)
    page.close()


def test_a_run_uses_the_gains_the_form_shows(browser: Browser, panel_server: Server):
    page = sign_in(browser, panel_server, "olga")
    # ff+pid active, k_p 8 applied; out-of-range input is refused in the field, not clamped
    page.select_option("[data-testid=switch-to]", "ff+pid")
    page.click("[data-testid=switch]")
    expect(page.get_by_test_id("active-controller")).to_have_text("ff+pid", timeout=5_000)
    page.fill("[data-testid=gain-k_p]", "500")
    page.dispatch_event("[data-testid=gain-k_p]", "change")
    expect(page.get_by_test_id("error-k_p")).to_contain_text("500 refused: allowed 0 … 50")
    expect(page.get_by_test_id("applied-k_p")).to_have_text("applied 5")  # nothing pending
    # Esc in a field cancels the edit and trips nothing
    page.fill("[data-testid=gain-k_d]", "3")
    page.press("[data-testid=gain-k_d]", "Escape")
    expect(page.get_by_test_id("gain-k_d")).to_have_value("0")
    page.wait_for_timeout(300)
    expect(page.get_by_test_id("state")).to_have_text("IDLE")
    # on/off gains are toggles; pending changes can be discarded
    page.check("[data-testid=toggle-derivative_on_measurement]")
    expect(page.get_by_test_id("applied-derivative_on_measurement")).to_contain_text("pending 1")
    page.click("[data-testid=discard-gains]")
    expect(page.get_by_test_id("applied-derivative_on_measurement")).to_have_text("applied 0")
    expect(page.get_by_test_id("error-k_p")).to_have_text("")
    page.fill("[data-testid=gain-k_p]", "8")
    page.dispatch_event("[data-testid=gain-k_p]", "change")
    expect(page.get_by_test_id("applied-k_p")).to_contain_text("pending 8")
    page.click("[data-testid=apply-gains]")
    expect(page.get_by_test_id("applied-k_p")).to_have_text("applied 8", timeout=5_000)
    expect(page.get_by_test_id("message-ok").last).to_contain_text("gains applied")
    page.fill("[data-testid=preset-name]", "kp8")
    page.click("[data-testid=save-preset]")
    expect(page.get_by_test_id("message-ok").last).to_contain_text("preset “kp8” saved")

    # a run of ff+fuzzy (the active controller becomes ff+fuzzy)
    page.select_option("[data-testid=run-controller]", "ff+fuzzy")
    expect(page.get_by_test_id("run-gains-hint")).to_contain_text("defaults of ff+fuzzy")
    click_start(page)
    expect(page.get_by_test_id("active-controller")).to_have_text("ff+fuzzy", timeout=5_000)
    stop_reset(page)

    # then ff+pid in the run form: the form says where its gains come from and shows k_p 8 (k_p 8 rings on
    # the form's 8-s lift at a predicted 39 deg/s, which admission refuses: docs/admission.md; over 12 s, 22.5)
    page.fill("input[name=lift_s]", "12")
    page.select_option("[data-testid=run-controller]", "ff+pid")
    expect(page.get_by_test_id("run-gains-hint")).to_contain_text("preset “kp8”")
    expect(page.get_by_test_id("run-gain-k_p")).to_have_text("8")
    page.screenshot(path=str(SHOTS / "run-form-gains.png"))
    click_start(page)
    run_id = current_run(page)
    expect(page.get_by_test_id("active-controller")).to_have_text("ff+pid", timeout=5_000)
    expect(page.get_by_test_id("applied-k_p")).to_have_text("applied 8", timeout=5_000)
    page.wait_for_timeout(1500)
    stop_reset(page)

    admin = panel_server.client(panel_server.token())
    run = admin.get(f"/api/runs/{run_id}").json()
    assert run["gains"]["k_p"] == 8.0 and run["controller"] == "ff+pid"
    started = next(e for e in run["events"] if e["kind"] == "run_started")
    assert started["data"]["gains"]["k_p"] == 8.0

    # the run page shows the run's gains
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{run_id}']").click()
    expect(page.get_by_test_id("used-gain-k_p")).to_have_text("8", timeout=10_000)
    expect(page.get_by_test_id("run-title")).to_contain_text(f"Run {run_id} · ff+pid")
    expect(page.get_by_test_id("run-options")).to_have_text(
        "gains: fixed for the run (no schedule) · payload: the typed 23.0 kg (no online estimate)"
    )
    page.screenshot(path=str(SHOTS / "run-page-gains.png"), full_page=True)
    no_page_errors(page)
    page.close()


def test_hold_banner_says_what_happened_and_what_next(browser: Browser, panel_server: Server):
    page = sign_in(browser, panel_server, "olga")
    for field, value in SHORT_LIFT.items():
        page.fill(f"input[name={field}]", value)
    page.select_option("[data-testid=run-controller]", "ff+fuzzy")
    page.select_option("[data-testid=run-gains-source]", "defaults")
    expect(page.get_by_test_id("run-gains-hint")).to_contain_text("defaults of ff+fuzzy")
    click_start(page)
    expect(page.get_by_test_id("message-ok").last).to_contain_text("started")
    run_id = current_run(page)
    # a gain change and a payload change during the run: marked on the live plots
    page.fill("[data-testid=gain-k_m]", "0.6")
    page.dispatch_event("[data-testid=gain-k_m]", "change")
    page.click("[data-testid=apply-gains]")
    expect(page.get_by_test_id("applied-k_m")).to_have_text("applied 0.6", timeout=5_000)
    page.fill("#sim-form input[name=payload_kg]", "25")
    page.click("#sim-form button")
    page.wait_for_function("Number(document.querySelector('[data-testid=angle]').textContent) > 45", timeout=15_000)
    kinds = page.evaluate("pamlab.marks.map((m) => m.kind)")
    assert "gain_change" in kinds and "payload_change" in kinds, kinds
    expect(page.get_by_test_id("live-axis")).to_contain_text("since the start of run")  # the grid's one time axis
    assert page.evaluate("pamlab.run.liftS") == pytest.approx(1.0)
    expect(page.get_by_test_id("run-clock")).to_contain_text(f"run {run_id}")
    page.screenshot(path=str(SHOTS / "panel-running.png"))

    page.click("[data-testid=run-stop]")
    expect(page.get_by_test_id("state")).to_have_text("HOLD", timeout=5_000)
    banner = page.get_by_test_id("banner")
    expect(banner).to_be_visible()
    expect(page.get_by_test_id("banner-title")).to_contain_text("HOLD")
    expect(page.get_by_test_id("banner-cause")).to_contain_text("operator stop by olga")
    expect(page.get_by_test_id("banner-when")).to_contain_text("by olga")
    expect(page.get_by_test_id("banner-when")).to_contain_text("next: Reset")
    assert page.evaluate("getComputedStyle(document.querySelector('#banner')).backgroundColor") == "rgb(240, 164, 0)"
    page.screenshot(path=str(SHOTS / "panel-hold-banner.png"))
    page.click("[data-testid=banner-reset]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)
    expect(page.get_by_test_id("banner-title")).to_have_text("Reset done")
    page.click("[data-testid=banner-lower]")
    expect(page.get_by_test_id("state")).to_have_text("LOWERING", timeout=5_000)
    expect(banner).to_be_hidden()
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=20_000)

    # Esc outside a field is STOP; the ESTOP banner offers Reset first (Lower waits for it)
    page.locator("body").click(position={"x": 5, "y": 400})
    page.keyboard.press("Escape")
    expect(page.get_by_test_id("state")).to_have_text("ESTOP", timeout=3_000)
    expect(page.get_by_test_id("banner-title")).to_contain_text("E-STOP")
    expect(page.get_by_test_id("banner-lower")).to_be_disabled()
    page.screenshot(path=str(SHOTS / "panel-estop-banner.png"))
    page.click("[data-testid=banner-reset]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)
    page.keyboard.press(" ")  # Space outside a field too
    expect(page.get_by_test_id("state")).to_have_text("ESTOP", timeout=3_000)
    page.click("[data-testid=banner-reset]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)

    # history: the run's plots are tall enough, marked, tables aligned by column type, events said once
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{run_id}']").click()
    expect(page.get_by_test_id("run-metrics")).to_contain_text("lift", timeout=10_000)
    heights = page.evaluate("Object.values(pamlab.runPlots).map((p) => p.bbox.height / devicePixelRatio)")
    assert min(heights) >= 160, heights
    events = page.get_by_test_id("run-events")
    expect(events).to_contain_text("k_m 0.5→0.6 (olga)")
    expect(events).to_contain_text("payload change")
    assert "run_started · run_started" not in events.inner_text()
    align = page.evaluate(
        """() => [...document.querySelectorAll('#run-metrics td, #runs td')].map((td) =>
            [td.className, getComputedStyle(td).textAlign])"""
    )
    assert {a for cls, a in align if cls == "num"} == {"right"}
    assert {a for cls, a in align if cls == "text"} == {"left"}
    headers = page.evaluate("[...document.querySelectorAll('#run-metrics th')].map((th) => th.textContent)")
    assert headers[1:3] == ["ν [rad²·s]", "ω"], headers
    page.screenshot(path=str(SHOTS / "run-history.png"), full_page=True)
    no_page_errors(page)
    page.close()


def test_a_viewer_is_read_only_but_may_stop(browser: Browser, panel_server: Server):
    page = sign_in(browser, panel_server, "vera")
    expect(page.get_by_test_id("readonly")).to_be_visible()
    forbidden = [
        "start",
        "run-stop",
        "reset",
        "lower",
        "apply-gains",
        "discard-gains",
        "gain-k_m",
        "switch-to",
        "switch",
        "presets",
        "load-preset",
        "preset-name",
        "save-preset",
        "run-gains-source",
        "run-feed-estimate",
    ]
    for test_id in forbidden:
        expect(page.get_by_test_id(test_id)).to_be_disabled()
    assert "viewer" in (page.get_by_test_id("start").get_attribute("title") or "")
    for button in page.locator("#gains button, #sim-form button, #sim-form input").all():
        expect(button).to_be_disabled()
    page.screenshot(path=str(SHOTS / "panel-viewer.png"))
    expect(page.get_by_test_id("stop")).to_be_enabled()
    page.click("[data-testid=stop]")
    expect(page.get_by_test_id("state")).to_have_text("ESTOP", timeout=3_000)
    expect(page.get_by_test_id("banner-reset")).to_be_disabled()
    admin = panel_server.client(panel_server.token())
    assert admin.post("/api/reset").status_code == 200
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)

    # signed out: no tabs, and STOP says what to do instead of "401"
    page.click("#signout")
    expect(page.locator("#tabs")).to_be_hidden()
    expect(page.locator("#readonly")).to_be_hidden()
    page.click("[data-testid=stop]")
    expect(page.get_by_test_id("message-error").last).to_contain_text("Sign in first")
    no_page_errors(page)
    page.close()


def test_the_3d_view_waits_for_a_gpu_or_the_operator_and_keeps_the_choice(browser: Browser, panel_server: Server):
    page = sign_in(browser, panel_server, "olga")
    try:
        # headless Chromium without a GPU draws WebGL in software: the view starts paused and says why
        assert page.evaluate("webglInSoftware()")
        expect(page.get_by_test_id("view3d-note")).to_contain_text("without a GPU")
        expect(page.get_by_test_id("view3d")).to_be_hidden()
        assert page.get_by_test_id("view3d").get_attribute("src") is None
        page.click("[data-testid=view3d-toggle]")
        expect(page.get_by_test_id("view3d")).to_be_visible()
        expect(page.get_by_test_id("view3d")).to_have_attribute("src", "/view3d/", timeout=5_000)
        expect(page.get_by_test_id("view3d-toggle")).to_have_text("Hide")
        page.reload()  # the operator's choice outlives a reload
        expect(page.get_by_test_id("view3d")).to_have_attribute("src", "/view3d/", timeout=10_000)
        page.click("[data-testid=view3d-toggle]")
        expect(page.get_by_test_id("view3d")).to_be_hidden()
        assert page.get_by_test_id("view3d").get_attribute("src") is None  # its frames stop with it
        expect(page.get_by_test_id("view3d-note")).to_have_text("Hidden. Show starts it again.")
        assert page.evaluate("localStorage.getItem('pamlab.view3d')") == "off"
        no_page_errors(page)
    finally:
        page.close()


def test_favicon_is_served(panel_server: Server):
    assert panel_server.client().get("/favicon.svg").status_code == 200
