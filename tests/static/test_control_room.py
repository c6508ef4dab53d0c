"""The panel as a control room (issue 24), at 1280x720, 768x1024 and 390x844: STOP in one place, the keys,
the data's age, the top bar's readouts, the Tuning view, the toggles, the users screen, the exports, and the
four traces on one screen. Screenshots go to reports/screenshots/control-room-*.png."""

# ruff: noqa: F811 - the browser fixture, imported from test_panel.py, is every test's argument

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from playwright.sync_api import Browser, Page, Route, expect

from tests.app.conftest import Server
from tests.static.test_panel import (  # noqa: F401 - the fixtures
    OPEN_PAGES,
    SHOTS,
    browser,
    close_pages,
    expose,
    new_page,
    no_page_errors,
    sign_in,
    submit_sign_in,
)
from tests.support.served import admin_client, served_with_users

LAPTOP, TABLET, PHONE = (1280, 720), (768, 1024), (390, 844)
SIZES = pytest.mark.parametrize("size", [LAPTOP, TABLET, PHONE], ids=lambda s: f"{s[0]}x{s[1]}")
TOUCH_PX = 44  # the smallest target a finger hits reliably


@pytest.fixture(scope="module")
def room(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    yield from served_with_users(tmp_path_factory, "room")


def _idle(server: Server) -> None:
    """Back to IDLE from whatever a test left (a latched trip, a run)."""
    client = admin_client(server)
    status = client.get("/api/status").json()
    if status.get("current_run"):
        client.post(f"/api/runs/{status['current_run']}/stop")
    client.post("/api/reset")


def _stop_box(page: Page) -> tuple[float, float, float, float]:
    box = page.get_by_test_id("stop").bounding_box()
    assert box is not None
    return (round(box["x"]), round(box["y"]), round(box["width"]), round(box["height"]))


def _start_run(page: Page) -> None:
    page.fill("input[name=hold_s]", "30")
    page.check("[data-testid=run-position]")  # wherever an earlier test left the arm
    page.click("[data-testid=start]")
    expect(page.get_by_test_id("state")).to_have_text(RUNNING, timeout=10_000)


RUNNING = re.compile("RUNNING|POSITIONING")


@SIZES
def test_stop_has_one_place_in_every_state(browser: Browser, room: Server, size: tuple[int, int]):
    _idle(room)
    page = browser.new_page(viewport={"width": size[0], "height": size[1]}, bypass_csp=True)
    OPEN_PAGES.append(page)
    page.goto(room.url)
    boxes = {"signed out": _stop_box(page)}
    page.close()
    page = sign_in(browser, room, "olga", size)
    boxes["idle"] = _stop_box(page)
    _start_run(page)
    boxes["run"] = _stop_box(page)
    page.evaluate("window.scrollTo(0, document.documentElement.scrollHeight)")
    boxes["run, scrolled"] = _stop_box(page)
    page.get_by_test_id("stop").click()
    expect(page.get_by_test_id("state")).to_have_text("ESTOP", timeout=3_000)
    expect(page.get_by_test_id("banner")).to_be_visible()
    boxes["estop banner"] = _stop_box(page)
    page.click("[data-testid=banner-reset]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=5_000)
    page.click("#tabs button[data-view=history]")
    boxes["history"] = _stop_box(page)
    page.close()
    page = sign_in(browser, room, "vera", size)
    expect(page.get_by_test_id("readonly")).to_be_visible()
    boxes["viewer"] = _stop_box(page)
    assert len(set(boxes.values())) == 1, boxes
    x, y, w, h = boxes["idle"]
    assert w >= TOUCH_PX and h >= TOUCH_PX, boxes["idle"]
    assert x + w <= size[0] and y >= 0
    no_page_errors(page)


@SIZES
def test_keys_stop_from_anywhere_and_space_keeps_its_job(browser: Browser, room: Server, size: tuple[int, int]):
    _idle(room)
    page = sign_in(browser, room, "olga", size)
    state = page.get_by_test_id("state")
    # Space on a checkbox ticks it (and stops nothing); on a button it presses it
    page.focus("[data-testid=run-feed-estimate]")
    page.keyboard.press(" ")
    expect(page.get_by_test_id("run-feed-estimate")).to_be_checked()
    page.focus("[data-testid=pause]")
    page.keyboard.press(" ")
    expect(page.get_by_test_id("pause")).to_have_text("Resume")
    page.keyboard.press(" ")
    expect(page.get_by_test_id("pause")).to_have_text("Pause")
    page.wait_for_timeout(300)
    expect(state).to_have_text("IDLE")
    # Esc with a dropdown focused stops at once
    page.focus("[data-testid=run-controller]")
    page.keyboard.press("Escape")
    expect(state).to_have_text("ESTOP", timeout=3_000)
    _idle(room)
    expect(state).to_have_text("IDLE", timeout=5_000)
    # in a text field with an edit: the first Esc cancels it, the next one stops
    page.fill("input[name=hold_s]", "7")
    page.keyboard.press("Escape")
    expect(page.locator("input[name=hold_s]")).to_have_value("5")
    page.wait_for_timeout(300)
    expect(state).to_have_text("IDLE")
    page.keyboard.press("Escape")
    expect(state).to_have_text("ESTOP", timeout=3_000)
    _idle(room)
    expect(state).to_have_text("IDLE", timeout=5_000)
    # Space where it operates nothing (the page) is STOP
    page.locator("#live-events").click()
    page.keyboard.press(" ")
    expect(state).to_have_text("ESTOP", timeout=3_000)
    _idle(room)
    no_page_errors(page)


@SIZES
def test_the_live_badge_shows_the_datas_age_and_late_data_is_dropped(
    browser: Browser, room: Server, size: tuple[int, int]
):
    _idle(room)
    page = sign_in(browser, room, "olga", size)
    link = page.get_by_test_id("link")
    expect(link).to_have_text(AGE, timeout=5_000)
    assert float(link.get_attribute("data-age") or "99") < 0.5
    expect(link).to_have_class("link link-up")
    # the same function the panel runs every 100 ms, asked at a later "now"
    grades = page.evaluate(
        """async () => {
            const m = await import('/js/liveplots.js');
            const live = await import('/js/live.js');
            window.pamlab.paused = true;  // the panel's own calls would put the badge back meanwhile
            const wall = live.lastSample.wall;
            const out = [];
            for (const later of [0.2, 0.8, 2.5]) {
                m.showAge(wall + later);
                const el = document.querySelector('[data-testid=link]');
                out.push([el.className, el.textContent]);
            }
            return out;
        }"""
    )
    assert [g[0] for g in grades] == ["link link-up", "link link-late", "link link-stale"], grades
    assert grades[1][1] == "live · 0.80 s" and grades[2][1] == "live · 2.50 s", grades
    # a message 5 s old: only its newest sample is kept, the others are counted as dropped
    dropped = page.evaluate(
        """async () => {
            const t = await import('/js/telemetry.js');
            const live = await import('/js/live.js');
            const before = window.pamlab.samplesDropped;
            const last = live.lastSample;
            const old = Date.now() / 1000 - 5;
            const samples = [1, 2, 3, 4, 5].map((k) =>
                ({ ...last, tick: last.tick + k, t: last.t + k * 0.02, wall: old + k * 0.02 }));
            t.onMessage({ type: 'telemetry', samples });
            return [window.pamlab.samplesDropped - before, live.lastSample.tick - last.tick];
        }"""
    )
    assert dropped == [4, 5], dropped
    no_page_errors(page)


AGE = re.compile(r"^live · \d+\.\d\d s$")


@SIZES
def test_the_top_bar_shows_every_readout(browser: Browser, room: Server, size: tuple[int, int]):
    _idle(room)
    page = sign_in(browser, room, "olga", size)
    expect(page.get_by_test_id("loop")).to_contain_text("Hz", timeout=5_000)
    for sel in ("#angle", "#pressure", "#payload", "#payload-estimate", "#loop", "#driver", "#link", "#state"):
        el = page.locator(sel)
        expect(el).to_be_visible()
        box = el.bounding_box()
        assert box is not None and box["width"] > 0, sel
        assert box["x"] >= 0 and box["x"] + box["width"] <= size[0] and box["y"] + box["height"] <= 80, (sel, box)
    overflow = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert overflow <= 0, overflow
    no_page_errors(page)


GRID_JOB = {
    "id": 41,
    "status": "completed",
    "status_reason": None,
    "kind": "grid",
    "controller": "fuzzy",
    "operator": "olga",
    "created_at": "2026-12-18T09:00:00Z",
    "started_at": "2026-12-18T09:00:00Z",
    "ended_at": "2026-12-18T09:00:05Z",
    "spec": {"fixed_gains": {"g2": 0.6}, "payloads_kg": [23]},
    "progress": {"points_done": 4, "points_total": 4, "rate_points_s": 1.0, "eta_s": None, "elapsed_s": 4.0},
    "result": {
        "kind": "grid",
        "axes": {"g1": [0.2, 0.4], "h": [0.5, 1.0]},
        "per_payload": [
            {
                "payload_kg": 23,
                "maps": {"nu": [[1, 2], [3, 4]], "omega": [[1, 2], [3, 4]], "j": [[1, 2], [3, 4]]},
                "best": {m: {"gains": {"g1": 0.2, "h": 0.5}} for m in ("nu", "omega", "j")},
            }
        ],
        "best_over_payloads": {"gains": {"g1": 0.2, "h": 0.5}},
    },
}


def _grid_job(page: Page) -> None:
    def jobs(route: Route) -> None:
        route.fulfill(json={"total": 1, "jobs": [GRID_JOB]})

    def one(route: Route) -> None:
        route.fulfill(json=GRID_JOB)

    page.route("**/api/tuning?limit=10", jobs)
    page.route("**/api/tuning/41", one)


@SIZES
def test_the_tuning_view_fits_and_asks_before_a_controller_switch(
    browser: Browser, room: Server, size: tuple[int, int]
):
    _idle(room)
    admin_client(room).put("/api/controller", json={"controller": "ff+pid", "gains": {}})
    page = sign_in(browser, room, "olga", size)
    _grid_job(page)
    tabs = page.evaluate("[...document.querySelectorAll('#tabs button')].map((b) => b.textContent.trim())")
    assert tabs.index("Tuning") < tabs.index("Sign out"), tabs
    page.click("[data-testid=tab-tuning]")
    page.locator("#tune-jobs tr[data-job='41']").click()
    expect(page.locator("#map-j .main-svg").first).to_be_attached(timeout=10_000)
    maps = [page.locator(f"#map-{m}").bounding_box() for m in ("nu", "omega", "j")]
    assert all(b is not None for b in maps)
    if size == LAPTOP:  # beside the form, on the first screen
        assert all(b["y"] < size[1] for b in maps if b), maps  # type: ignore[index]
    else:  # three in a row at 768 (112 px each at 390 before: clipped colour bars), one per row on a phone
        least = 220 if size == TABLET else size[0] - 60
        assert min(b["width"] for b in maps if b) >= least, maps
    page.screenshot(path=str(SHOTS / f"control-room-tuning-{size[0]}x{size[1]}.png"))
    # Apply best J of a fuzzy job while ff+pid is live: said and asked first
    page.click("[data-testid=tune-apply]")
    expect(page.get_by_test_id("tune-confirm-text")).to_have_text(
        "This switches the live controller from ff+pid to fuzzy, with g2 0.600, g1 0.200, h 0.500."
    )
    page.click("[data-testid=tune-confirm-no]")
    expect(page.get_by_test_id("tune-applied")).to_have_text("not applied: the live controller stays ff+pid")
    assert admin_client(room).get("/api/status").json()["controller"] == "ff+pid"
    page.click("[data-testid=tune-apply]")
    page.click("[data-testid=tune-confirm-yes]")
    expect(page.get_by_test_id("tune-applied")).to_contain_text("switched the live controller from ff+pid to fuzzy")
    assert admin_client(room).get("/api/status").json()["controller"] == "fuzzy"
    page.close()
    # a viewer cannot start a job
    page = sign_in(browser, room, "vera", size)
    page.click("[data-testid=tab-tuning]")
    expect(page.get_by_test_id("tune-start")).to_be_disabled()
    no_page_errors(page)


@SIZES
def test_a_switch_gains_name_never_overlaps_its_toggle(browser: Browser, room: Server, size: tuple[int, int]):
    _idle(room)
    admin_client(room).put("/api/controller", json={"controller": "ff+pid", "gains": {}})
    page = sign_in(browser, room, "olga", size)
    row = page.locator(".gain.switch[data-gain=derivative_on_measurement]")
    expect(row).to_be_visible(timeout=5_000)
    name = row.locator(".name").bounding_box()
    toggle = row.locator(".toggle").bounding_box()
    assert name is not None and toggle is not None
    apart = (
        name["y"] + name["height"] <= toggle["y"] + 0.5
        or toggle["y"] + toggle["height"] <= name["y"] + 0.5
        or name["x"] + name["width"] <= toggle["x"] + 0.5
    )
    assert apart, (name, toggle)
    # the name's text fits its box (nothing drawn over the toggle's text)
    assert page.evaluate(
        "(() => { const n = document.querySelector('.gain.switch[data-gain=derivative_on_measurement] .name');"
        " return n.scrollWidth <= n.clientWidth + 1; })()"
    )
    no_page_errors(page)


def _sign_in_admin(browser: Browser, room: Server, size: tuple[int, int]) -> Page:
    page = new_page(browser, size)
    submit_sign_in(page, room, "ada")
    expect(page.get_by_test_id("state")).not_to_have_text("—", timeout=15_000)
    return page


@SIZES
def test_the_admin_manages_users_under_the_apis_rules(browser: Browser, room: Server, size: tuple[int, int]):
    name = f"uma{size[0]}"
    page = _sign_in_admin(browser, room, size)
    page.click("[data-testid=tab-users]")
    expect(page.get_by_test_id("user-row-ada")).to_be_visible(timeout=5_000)
    # the admin's own row: neither demoted nor removed from here
    expect(page.get_by_test_id("user-role-ada")).to_be_disabled()
    expect(page.get_by_test_id("user-remove-ada")).to_be_disabled()
    page.fill("[data-testid=user-add-name]", name)
    page.fill("[data-testid=user-add-password]", "a-long-password-1")
    page.select_option("[data-testid=user-add-role]", "operator")
    page.click("[data-testid=user-add-submit]")
    expect(page.get_by_test_id(f"user-role-{name}")).to_have_value("operator", timeout=5_000)
    page.select_option(f"[data-testid=user-role-{name}]", "viewer")
    expect(page.get_by_test_id("message-ok").last).to_contain_text(f"{name} is now viewer")
    users = {u["username"]: u["role"] for u in admin_client(room).get("/api/users").json()}
    assert users[name] == "viewer"
    page.fill(f"[data-testid=user-password-{name}]", "another-password-2")
    page.click(f"[data-testid=user-set-password-{name}]")
    expect(page.get_by_test_id("message-ok").last).to_contain_text(f"password of {name} set")
    assert room.token(name, "another-password-2")
    overflow = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert overflow <= 0, overflow
    page.screenshot(path=str(SHOTS / f"control-room-users-{size[0]}x{size[1]}.png"))
    page.click(f"[data-testid=user-remove-{name}]")
    expect(page.get_by_test_id(f"user-remove-{name}")).to_have_text(f"Remove {name}?")
    page.click(f"[data-testid=user-remove-{name}]")
    expect(page.get_by_test_id(f"user-row-{name}")).to_have_count(0, timeout=5_000)
    # a bad password is the server's 422, said on the screen
    page.fill("[data-testid=user-add-name]", name)
    page.fill("[data-testid=user-add-password]", "x")
    page.click("[data-testid=user-add-submit]")
    expect(page.get_by_test_id("users-error")).to_contain_text("password")
    page.close()
    # not for an operator
    page = sign_in(browser, room, "olga", size)
    expect(page.get_by_test_id("tab-users")).to_be_hidden()
    no_page_errors(page)


@SIZES
def test_four_traces_on_one_screen_and_refilled_after_a_reload(browser: Browser, room: Server, size: tuple[int, int]):
    _idle(room)
    page = sign_in(browser, room, "olga", size)
    idle_bg = page.evaluate("getComputedStyle(document.querySelector('[data-testid=state]')).backgroundColor")
    assert idle_bg == "rgb(59, 67, 84)", idle_bg  # IDLE is neutral, not green
    _start_run(page)
    page.wait_for_timeout(3000)
    page.evaluate("window.scrollTo(0, 0)")
    plots = [page.get_by_test_id(f"plot-{k}").bounding_box() for k in ("angle", "pressure", "valve", "error")]
    assert all(b is not None for b in plots)
    heights = page.evaluate("Object.values(pamlab.plots).map((p) => p.bbox.height / devicePixelRatio)")
    assert min(heights) >= 150, heights
    if size == LAPTOP:  # 2x2, all four on the first screen
        assert all(b["y"] + b["height"] <= size[1] for b in plots if b), plots  # type: ignore[index]
        assert plots[0]["y"] == plots[1]["y"] and plots[2]["y"] == plots[3]["y"], plots  # type: ignore[index]
    else:  # the traces come before the run form
        form = page.locator(".area-run").bounding_box()
        assert form is not None and plots[3]["y"] < form["y"], (plots, form)  # type: ignore[index]
    page.screenshot(path=str(SHOTS / f"control-room-{size[0]}x{size[1]}.png"))
    expect(page.get_by_test_id("live-readout")).to_contain_text("θd − θ")
    # after a reload the plots and events start from the run's record, not empty. The run is started from
    # the API: a panel-started one holds when its panel's WebSocket is gone for 2 s, as a reload may take
    _idle(room)
    run = {"payload_kg": 23, "controller": "ff+fuzzy", "position_rate_deg_s": 5}
    run["trajectory"] = {"kind": "lift-hold-return", "lift_s": 12, "hold_s": 30, "return_s": 12}  # admitted
    assert admin_client(room).post("/api/runs", json=run).status_code == 201
    expect(page.get_by_test_id("state")).to_have_text(RUNNING, timeout=10_000)
    page.wait_for_timeout(3000)
    page.reload()
    expose(page)
    expect(page.get_by_test_id("link")).to_contain_text("live", timeout=15_000)
    page.wait_for_function("pamlab.refilled > 50", timeout=20_000)
    span_s = page.evaluate("live.t[live.t.length - 1] - live.t[0]")
    assert span_s >= 2.5, span_s
    expect(page.get_by_test_id("live-events")).to_contain_text("run started", timeout=5_000)
    _idle(room)
    no_page_errors(page)


@SIZES
def test_the_run_page_exports_json_and_plots_the_error(
    browser: Browser, room: Server, size: tuple[int, int], tmp_path: Path
):
    _idle(room)
    runs = admin_client(room).get("/api/runs?limit=1").json()["items"]
    if not runs:
        pytest.skip("no run recorded yet in this module's server")  # the tests above record several
    page = sign_in(browser, room, "olga", size)
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{runs[0]['id']}']").click()
    expect(page.get_by_test_id("run-plot-error").locator(".uplot")).to_be_visible(timeout=10_000)
    with page.expect_download() as download:
        page.click("[data-testid=export-json]")
    path = tmp_path / "run.json"
    download.value.save_as(path)
    data = json.loads(path.read_text())
    assert data["run_id"] == runs[0]["id"] and "state" in data["columns"] and "payload_model_kg" in data["columns"]
    overflow = page.evaluate("document.documentElement.scrollWidth - window.innerWidth")
    assert overflow <= 0, overflow
    no_page_errors(page)


def test_the_run_page_overlays_the_models_replay(browser: Browser, room: Server):
    _idle(room)
    admin = admin_client(room)
    run = {"payload_kg": 23, "controller": "ff+fuzzy", "position_rate_deg_s": 5}
    run["trajectory"] = {"kind": "lift-hold-return", "lift_s": 12, "return_s": 12}  # slow: admitted anywhere
    page = sign_in(browser, room, "olga", LAPTOP)
    created = admin.post("/api/runs", json=run)
    assert created.status_code == 201, created.text
    expect(page.get_by_test_id("state")).to_have_text(RUNNING, timeout=10_000)
    page.wait_for_timeout(2000)
    _idle(room)  # stopped, so it has ended: a twin is of an ended run
    runs = [created.json()]
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{runs[0]['id']}']").click()
    expect(page.get_by_test_id("run-twin-note")).to_contain_text("RMS", timeout=60_000)
    expect(page.get_by_test_id("run-plot-twin").locator(".uplot")).to_be_visible()
    series = page.evaluate("pamlab.runPlots.twin.series.map((s) => s.label)")
    assert series[1:] == ["θ recorded", "θ twin"], series
    no_page_errors(page)
