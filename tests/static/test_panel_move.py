"""The panel's Move (its form and the banner's button), a run started from where the arm is, and the rig's
payload beside the typed one (issue 19, 25 and 38), in headless Chromium against a real pamlab serve."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, expect

from tests.app.conftest import Server
from tests.static.test_panel import SHOTS, browser, close_pages, no_page_errors, sign_in  # noqa: F401
from tests.support.served import served_with_users

QUICK = {"rest_s": "1", "lift_s": "2", "hold_angle_deg": "30", "hold_s": "1", "return_s": "2", "final_rest_s": "1"}


@pytest.fixture(scope="module")
def move_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    yield from served_with_users(tmp_path_factory, "move", {"olga": "operator"}, view3d=False)


def test_the_rigs_payload_is_shown_beside_the_typed_one_with_a_warning(browser: Browser, move_server: Server):  # noqa: F811
    page = sign_in(browser, move_server, "olga")
    shown = page.get_by_test_id("rig-payload")
    # the simulated rig carries nobody; the form's default is 23 kg: a 23-kg run would be a 0-kg run told 23
    expect(shown).to_contain_text("simulated: 0.0 kg · typed: 23.0 kg", timeout=10_000)
    expect(shown).to_have_class(re.compile(r"\bwarn\b"))
    expect(shown).to_contain_text("differ by 23.0 kg")
    page.fill("[data-testid=payload]", "1.5")
    expect(shown).not_to_have_class(re.compile(r"\bwarn\b"))
    expect(shown).to_contain_text("typed: 1.5 kg")
    no_page_errors(page)


def test_move_from_the_form_and_the_banner_and_a_run_started_where_the_arm_is(browser: Browser, move_server: Server):  # noqa: F811
    page = sign_in(browser, move_server, "olga")
    state, title = page.get_by_test_id("state"), page.get_by_test_id("banner-title")
    page.fill("[data-testid=move-angle]", "30")
    page.click("[data-testid=move]")
    expect(state).to_have_text("POSITIONING", timeout=5_000)
    expect(title).to_contain_text("POSITIONING")
    expect(state).to_have_text("IDLE", timeout=30_000)
    assert float(page.get_by_test_id("angle").inner_text()) == pytest.approx(30.0, abs=2.5)
    # the run form's trajectory starts at 10 deg: the banner says so and offers the move
    expect(title).to_contain_text("away from the run's start", timeout=5_000)
    expect(page.get_by_test_id("banner-move")).to_have_text("Move to 10.0°")
    page.screenshot(path=str(SHOTS / "panel-away-from-start.png"))

    # a start from here with the positioning ramp: POSITIONING, then the run itself
    for field, value in QUICK.items():
        page.fill(f"input[name={field}]", value)
    page.fill("[data-testid=payload]", "0")
    page.check("[data-testid=run-position]")
    page.click("[data-testid=start]")
    expect(state).to_have_text("POSITIONING", timeout=5_000)
    expect(state).to_have_text("RUNNING", timeout=30_000)
    expect(state).to_have_text("IDLE", timeout=30_000)

    # from the banner: up to 30 again with the form, back with the banner's button
    page.fill("[data-testid=move-angle]", "30")
    page.click("[data-testid=move]")
    expect(state).to_have_text("POSITIONING", timeout=5_000)
    expect(state).to_have_text("IDLE", timeout=30_000)
    page.click("[data-testid=banner-move]")
    expect(state).to_have_text("POSITIONING", timeout=5_000)
    expect(state).to_have_text("IDLE", timeout=30_000)
    assert float(page.get_by_test_id("angle").inner_text()) == pytest.approx(10.0, abs=2.5)
    expect(page.get_by_test_id("banner")).to_be_hidden()
    no_page_errors(page)


def test_a_start_away_from_the_trajectory_without_the_ramp_says_how(browser: Browser, move_server: Server):  # noqa: F811
    page = sign_in(browser, move_server, "olga")
    page.fill("[data-testid=move-angle]", "25")
    page.click("[data-testid=move]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=30_000)
    page.wait_for_function("Number(document.querySelector('[data-testid=angle]').textContent) > 20")
    page.uncheck("[data-testid=run-position]")
    page.click("[data-testid=start]")
    expect(page.get_by_test_id("run-error")).to_contain_text("positioning ramp", timeout=5_000)
    page.click("[data-testid=banner-move]")
    expect(page.get_by_test_id("state")).to_have_text("IDLE", timeout=30_000)
    no_page_errors(page)
