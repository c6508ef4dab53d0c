"""The panel's run tools against one real pamlab serve (3D view on): the 3D view fills its frame uncovered at
1280x720, 768x1024 and 390x844; a replay from the run page; the run list's twin residual; a planned
trajectory's preview; and every page loaded as viewer, operator and admin answers no 4xx or 5xx."""

# ruff: noqa: F811 - the browser fixture, imported from test_panel.py, is every test's argument

from __future__ import annotations

import io
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest
from matplotlib import image
from playwright.sync_api import Browser, Page, Request, Response, Route, expect

from tests.app.conftest import Server
from tests.static.test_panel import (  # noqa: F401 - the fixtures
    OPEN_PAGES,
    browser,
    close_pages,
    expose,
    new_page,
    no_page_errors,
    sign_in,
    submit_sign_in,
)
from tests.support.served import admin_client, served_with_users
from tests.support.wait import wait_for

LAPTOP, TABLET, PHONE = (1280, 720), (768, 1024), (390, 844)
SIZES = pytest.mark.parametrize("size", [LAPTOP, TABLET, PHONE], ids=lambda s: f"{s[0]}x{s[1]}")
# the arm's pixels span at least this share of the canvas's height (the old camera: about half)
ARM_HEIGHT_SHARE = 0.7
INK = 0.86  # a pixel darker than this in any channel (of 1) is drawn: the canvas is white behind the arm
DRIFT_DEG = 1.0  # static/js/history.js DRIFT_DEG


@pytest.fixture(scope="module")
def tools(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    yield from served_with_users(tmp_path_factory, "tools")


def _ended_run(server: Server) -> int:
    """A short recorded run, stopped after its first second, the arm back to IDLE: one to replay."""
    client = admin_client(server)
    client.post("/api/reset")
    run = {"payload_kg": 23, "controller": "ff+fuzzy", "position_rate_deg_s": 5}
    run["trajectory"] = {"kind": "lift-hold-return", "lift_s": 12, "return_s": 12}
    created = client.post("/api/runs", json=run)
    assert created.status_code == 201, created.text
    run_id = int(created.json()["id"])
    wait_for(lambda: client.get("/api/status").json().get("current_run") == run_id, 10.0, 0.1)

    def a_second_in() -> bool:  # of samples to plot under the replay (the record counts them at the end)
        started = client.get(f"/api/runs/{run_id}").json()["started_at"]
        return started is not None and datetime.now(UTC) - datetime.fromisoformat(started) >= timedelta(seconds=1)

    wait_for(a_second_in, 15.0, 0.2)
    client.post(f"/api/runs/{run_id}/stop")
    wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["status"] != "running", 10.0, 0.1)
    client.post("/api/reset")
    return run_id


def _arm_rows(page: Page) -> tuple[float, float, float]:
    """(top, bottom, canvas height) of the drawn pixels on the 3D view's canvas, in CSS px."""
    page.evaluate("document.querySelector('#view3d').scrollIntoView({ block: 'center' })")
    canvas = page.frame_locator("#view3d").locator("canvas").first.bounding_box()
    assert canvas is not None
    inner = {"x": canvas["x"] + 2, "y": canvas["y"] + 2, "width": canvas["width"] - 4, "height": canvas["height"] - 4}
    pixels = image.imread(io.BytesIO(page.screenshot(clip=inner)), format="png")
    drawn = np.nonzero((pixels[:, :, :3] < INK).any(axis=2).any(axis=1))[0]
    if drawn.size == 0:
        return (0.0, 0.0, inner["height"])
    scale = pixels.shape[0] / inner["height"]
    return (drawn[0] / scale, (drawn[-1] + 1) / scale, inner["height"])


@SIZES
def test_the_3d_view_fills_its_frame_and_nothing_covers_the_arm(browser: Browser, tools: Server, size: tuple[int, int]):
    page = sign_in(browser, tools, "olga", size)
    page.click("[data-testid=view3d-toggle]")  # paused where WebGL is drawn in software, as here
    expect(page.get_by_test_id("view3d")).to_have_attribute("src", "/view3d/", timeout=5_000)
    frame = page.frame_locator("#view3d")
    # WebGL is drawn in software here: beside the other tier's worker the first frames take a minute
    expect(frame.locator("canvas").first).to_be_visible(timeout=90_000)
    rows: list[tuple[float, float, float]] = []

    def drawn() -> bool:
        rows.append(_arm_rows(page))
        top, bottom, height = rows[-1]
        return bottom - top >= ARM_HEIGHT_SHARE * height

    try:
        wait_for(drawn, 90.0, 0.5)
    except AssertionError as exc:
        raise AssertionError(f"the arm spans too little of its frame: {rows[-3:]}") from exc
    # viser's software-WebGL notice and its "Connected" panel: not over the canvas
    expect(frame.locator("#webgl-software-rendering")).to_be_hidden()
    expect(frame.get_by_text("Connected", exact=True)).to_be_hidden()
    # the frame itself fits the page's width
    box = page.get_by_test_id("view3d").bounding_box(timeout=90_000)
    assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= size[0], box
    page.click("[data-testid=view3d-toggle]")  # its frames stop: the other tests share two cores
    no_page_errors(page)


def test_a_replay_from_the_run_page_overlays_the_recorded_run(browser: Browser, tools: Server):
    source = _ended_run(tools)
    page = sign_in(browser, tools, "olga", LAPTOP)
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{source}']").click()
    expect(page.get_by_test_id("replay-controller")).to_have_value("ff+fuzzy", timeout=10_000)
    # the form starts from the gains the run ran with; another controller: its defaults
    page.select_option("[data-testid=replay-controller]", "ff+pid")
    page.fill("[data-testid=replay-gain-k_p]", "6")
    page.select_option("[data-testid=replay-model]", "preset:rig-like")
    expect(page.get_by_test_id("replay-version")).to_be_hidden()  # a preset has no versions
    with page.expect_response(lambda r: r.url.endswith(f"/api/runs/{source}/replay")) as answer:
        page.click("[data-testid=replay-start]")
    assert answer.value.status == 201, answer.value.text()
    made = answer.value.json()
    sent = answer.value.request.post_data_json
    assert sent["controller"] == "ff+pid" and sent["model"] == {"name": "rig-like"} and sent["gains"]["k_p"] == 6
    assert made["source_run_id"] == source and made["status"] == "completed"
    # overlaid on the recorded run, with both runs' metrics
    expect(page.get_by_test_id("run-plot-replay").locator(".uplot")).to_be_visible(timeout=10_000)
    series = page.evaluate("pamlab.runPlots.replay.series.map((s) => s.label)")
    assert series[1:] == ["θd", f"θ run {source}", f"θ replay {made['id']}"], series
    drawn = page.evaluate("pamlab.runPlots.replay.data[3].filter((v) => v !== null).length")
    assert drawn > 100, drawn
    expect(page.get_by_test_id(f"replay-metrics-{source}")).to_contain_text("recorded")
    replayed = page.get_by_test_id(f"replay-metrics-{made['id']}")
    expect(replayed).to_contain_text(f"{made['metrics']['rms_error_deg']:.2f}")
    stored = admin_client(tools).get(f"/api/runs/{made['id']}").json()
    assert stored["gains"]["k_p"] == pytest.approx(6.0)
    # a bad gain is the API's 422, said under the form
    page.fill("[data-testid=replay-gain-k_p]", "-1")
    page.click("[data-testid=replay-start]")
    expect(page.get_by_test_id("replay-error")).to_contain_text("k_p", timeout=10_000)
    no_page_errors(page)
    page.close()
    # a viewer sees the form greyed out
    page = sign_in(browser, tools, "vera", LAPTOP)
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{source}']").click()
    expect(page.get_by_test_id("replay-controller")).to_have_value("ff+fuzzy", timeout=10_000)
    expect(page.get_by_test_id("replay-start")).to_be_disabled()
    expect(page.get_by_test_id("replay-model")).to_be_disabled()
    no_page_errors(page)


def test_the_run_list_shows_the_twins_residual(browser: Browser, tools: Server):
    if not admin_client(tools).get("/api/runs?limit=1").json()["items"]:
        _ended_run(tools)
    page = sign_in(browser, tools, "vera", LAPTOP)
    page.click("#tabs button[data-view=history]")
    items = admin_client(tools).get("/api/runs?limit=200").json()["items"]
    expect(page.locator("#runs tbody tr")).to_have_count(len(items), timeout=10_000)
    for item in items:  # the API's own items: "—" while it has no twin_residual_deg (or null), else the number
        value = item.get("twin_residual_deg")
        cell = page.get_by_test_id(f"twin-residual-{item['id']}")
        expect(cell).to_have_text("—" if value is None else f"{value:.2f}")
        drifting = value is not None and value > DRIFT_DEG
        assert ("drifting" in (cell.get_attribute("class") or "")) == drifting, item
    # the cell as it is for a number on either side of the threshold (the field present)
    expose(page)
    cells = page.evaluate(
        """async () => {
            const h = await import('/js/history.js');
            return [0.4, 1.7].map((v) => h.residualCell({ id: 1, twin_residual_deg: v }));
        }"""
    )
    assert ">0.40<" in cells[0] and "drifting" not in cells[0], cells
    assert ">1.70<" in cells[1] and 'class="drifting"' in cells[1], cells
    head = page.locator("#runs thead th[data-sort=twin_residual_deg]")
    assert "over 1°" in (head.get_attribute("title") or "")
    no_page_errors(page)


def test_a_preview_answered_after_a_newer_one_does_not_replace_it(browser: Browser, tools: Server):
    # on a loaded machine a preview can answer after the next one: the form's own (newest) plan stands
    admin_client(tools).post("/api/reset")
    page = sign_in(browser, tools, "olga", LAPTOP)
    held = []

    def hold_the_first_planned(route: Route) -> None:
        if not held and '"planned"' in (route.request.post_data or ""):
            held.append(route)  # answered later, below
            return
        route.continue_()

    page.route("**/api/trajectory/preview", hold_the_first_planned)
    page.select_option("select[name=kind]", "planned")  # its preview is held
    for _ in range(200):  # playwright runs the route handler only while the test is in one of its calls
        if held:
            break
        page.wait_for_timeout(50)
    assert held, "no planned preview was sent"
    page.fill("[data-testid=planned-hold-angle]", "40")
    note = page.get_by_test_id("plan-note")
    expect(note).to_contain_text("plan: lift", timeout=10_000)
    newest = note.inner_text()
    with page.expect_response(lambda r: r.url.endswith("/api/trajectory/preview")):
        held[0].continue_()
    page.wait_for_timeout(300)  # time for the page's handler of the late answer, which must change nothing
    assert note.inner_text() == newest


def test_a_planned_trajectory_previews_its_plan_and_prediction(browser: Browser, tools: Server):
    admin_client(tools).post("/api/reset")
    page = sign_in(browser, tools, "olga", LAPTOP)
    page.select_option("select[name=kind]", "planned")
    page.fill("[data-testid=planned-hold-angle]", "70")
    page.fill("[data-testid=payload]", "23")
    note = page.get_by_test_id("plan-note")
    expect(note).to_contain_text("plan: lift", timeout=10_000)
    expect(note).to_contain_text("predicted with ff+fuzzy at 23.0 kg")
    expect(note).to_contain_text("RMS error")
    fastest = page.get_by_test_id("plan-fastest")
    if fastest.is_visible():  # refused at the rate typed: the fastest admitted one is offered, and admitted
        expect(page.get_by_test_id("run-error")).to_contain_text("would be refused")
        fastest.click()
        expect(page.get_by_test_id("run-error")).to_have_text("", timeout=10_000)
        assert float(page.get_by_test_id("planned-rate").input_value()) < 30

    def preview_of_4_s(request: Request) -> bool:
        # not an earlier preview still going out (the fastest rate's, a debounced one): the one of this edit
        if request.method != "POST" or not request.url.endswith("/api/trajectory/preview"):
            return False
        return (request.post_data_json or {}).get("trajectory", {}).get("hold_s") == 4

    with page.expect_request(preview_of_4_s) as sent:
        page.fill("[data-testid=planned-hold-s]", "4")
    body = sent.value.post_data_json
    assert body["trajectory"]["kind"] == "planned" and body["trajectory"]["payload_kg"] == 23
    assert body["trajectory"]["hold_angle_deg"] == 70 and body["trajectory"]["hold_s"] == 4
    assert body["fastest_rate"] is True
    no_page_errors(page)


class Answers:
    """Every answer the page (and its 3D frame) gets, the errors among them, and the requests still open."""

    def __init__(self, page: Page) -> None:
        self.page = page
        self.bad: list[str] = []
        self.open: set[Request] = set()
        page.on("request", lambda r: self.open.add(r) if r.url.startswith("http") else None)  # not blob:
        page.on("requestfinished", self.open.discard)
        page.on("requestfailed", self.open.discard)
        page.on("response", self.seen)

    def seen(self, response: Response) -> None:
        if response.status >= 400:
            self.bad.append(f"{response.status} {response.request.method} {response.url}")

    def settled(self, timeout_s: float = 30.0) -> None:
        # the status poll (every second) aside. Playwright's sync API hands its events (requestfinished)
        # to these handlers only inside its own calls: each look makes one (a round trip to the page), or
        # an answer that came while the test waited stayed "open" however long it waited (issue 24's note)
        def done() -> bool:
            self.page.evaluate("0")
            return all(r.url.endswith("/api/status") for r in self.open)

        try:
            wait_for(done, timeout_s, 0.05)
        except AssertionError as exc:
            raise AssertionError(f"still open: {[(r.method, r.url, r.resource_type) for r in self.open]}") from exc


@pytest.mark.parametrize("user", ["vera", "olga", "ada"])
def test_no_page_of_the_panel_answers_an_error(browser: Browser, tools: Server, user: str):
    runs = admin_client(tools).get("/api/runs?limit=1").json()["items"]
    run_id = runs[0]["id"] if runs else _ended_run(tools)
    page = new_page(browser, LAPTOP)
    answers = Answers(page)
    page.add_init_script("localStorage.setItem('pamlab.view3d', 'on')")  # the 3D view's requests too
    submit_sign_in(page, tools, user)
    expect(page.get_by_test_id("link")).to_contain_text("live", timeout=15_000)
    expect(page.get_by_test_id("view3d")).to_have_attribute("src", "/view3d/", timeout=10_000)
    expect(page.frame_locator("#view3d").locator("canvas").first).to_be_attached(timeout=30_000)
    shown = {
        "history": f"#runs tbody tr[data-id='{run_id}']",
        "tuning": "#tune-jobs tr",
        "control": "[data-testid=gains] .gain",
        "users": "[data-testid=user-row-ada]",
    }
    for view, selector in shown.items():
        if view == "users" and user != "ada":
            continue
        page.click(f"#tabs button[data-view={view}]")
        expect(page.locator(selector).first).to_be_visible(timeout=10_000)
        answers.settled()
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{run_id}']").click()
    expect(page.get_by_test_id("run-plot-error").locator(".uplot")).to_be_visible(timeout=10_000)
    expect(page.get_by_test_id("run-twin-note")).not_to_be_empty(timeout=60_000)
    answers.settled()
    answers.open.clear()  # what the page had in flight ends with it, unreported
    page.reload()  # signed in already: the panel starts from its stored token
    expect(page.get_by_test_id("link")).to_contain_text("live", timeout=15_000)
    expect(page.frame_locator("#view3d").locator("canvas").first).to_be_attached(timeout=30_000)
    answers.settled()
    assert answers.bad == [], answers.bad
