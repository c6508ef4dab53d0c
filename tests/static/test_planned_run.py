"""A planned run from the panel (issue 23: `"kind": "planned"`): the operator chooses planned and a payload,
the preview shows the plan with the predicted peak speed and error, Start runs it, the run ends, and its
page says it was planned, for which payload and at which rate."""

# ruff: noqa: F811 - the browser fixture, imported from test_panel.py, is every test's argument

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, expect

from tests.app.conftest import Server
from tests.static.test_panel import OPEN_PAGES, browser, close_pages, no_page_errors, sign_in  # noqa: F401
from tests.static.test_run_tools import Answers
from tests.support.served import served_with_users
from tests.support.wait import wait_for

PAYLOAD_KG = 11.0
HOLD_ANGLE_DEG = 30.0  # 10 -> 30 deg: the lift and return take about a second each, the run some 13 s
SPEED_LIMIT_DEG_S = 33.0  # the admission's: the 30 deg/s limit + 10 % (docs/admission.md)


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    yield from served_with_users(tmp_path_factory, "planned", {"olga": "operator"}, view3d=False)


def _number(text: str, pattern: str) -> float:
    found = re.search(pattern, text)
    assert found is not None, (pattern, text)
    return float(found.group(1))


def test_a_planned_run_is_previewed_started_and_recorded_as_planned(browser: Browser, planned: Server):
    page = sign_in(browser, planned, "olga", (1280, 720))
    answers = Answers(page)  # every answer from here on: none an error (issue 24)
    page.select_option("select[name=kind]", "planned")
    page.fill("[data-testid=planned-hold-angle]", f"{HOLD_ANGLE_DEG:g}")
    page.fill("[data-testid=planned-hold-s]", "1")
    with page.expect_response(
        lambda r: r.url.endswith("/api/trajectory/preview") and r.request.post_data_json["payload_kg"] == PAYLOAD_KG
    ) as previewed:
        page.fill("[data-testid=payload]", f"{PAYLOAD_KG:g}")
    preview = previewed.value.json()
    if not preview["prediction"]["admitted"]:  # refused at the typed rate: the fastest admitted one is offered
        expect(page.get_by_test_id("run-error")).to_contain_text("would be refused", timeout=10_000)
        with page.expect_response(lambda r: r.url.endswith("/api/trajectory/preview")) as previewed:
            page.click("[data-testid=plan-fastest]")
        preview = previewed.value.json()
    prediction = preview["prediction"]
    assert preview["plan"] is not None and prediction["admitted"], preview
    note = page.get_by_test_id("plan-note")
    expect(note).to_contain_text(f"predicted with ff+fuzzy at {PAYLOAD_KG:.1f} kg", timeout=10_000)
    shown = note.inner_text()
    peak = _number(shown, r"peak speed ([\d.]+) °/s")
    rms = _number(shown, r"RMS error ([\d.]+)°")
    assert peak == pytest.approx(prediction["peak_speed_deg_s"], abs=0.06) and 0 < peak <= SPEED_LIMIT_DEG_S
    assert rms == pytest.approx(prediction["rms_error_deg"], abs=0.006) and rms < 5.0
    expect(page.get_by_test_id("run-error")).to_have_text("")

    with page.expect_response(lambda r: r.url.endswith("/api/runs") and r.request.method == "POST") as started:
        page.click("[data-testid=start]")
    assert started.value.status == 201, started.value.text()
    run = started.value.json()
    sent = run["trajectory"]
    assert sent["kind"] == "planned" and sent["payload_kg"] == PAYLOAD_KG and sent["hold_angle_deg"] == HOLD_ANGLE_DEG
    client = planned.client(planned.token())
    ended = wait_for(
        lambda: (r := client.get(f"/api/runs/{run['id']}").json())["status"] not in ("pending", "running") and r,
        preview["duration_s"] + 30.0,
        0.2,
    )
    assert ended["status"] == "completed", ended
    assert ended["metrics"]["rms_error_deg"] < 5.0

    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{run['id']}']").click()
    expect(page.get_by_test_id("run-title")).to_contain_text(f"Run {run['id']} · ff+fuzzy", timeout=10_000)
    trajectory = page.get_by_test_id("run-trajectory")
    expect(trajectory).to_contain_text("planned")
    expect(trajectory).to_contain_text(f"10.0 → {HOLD_ANGLE_DEG:.1f}°")
    expect(trajectory).to_contain_text(f"for {PAYLOAD_KG:.1f} kg")
    answers.settled()
    assert answers.bad == [], answers.bad
    no_page_errors(page)
