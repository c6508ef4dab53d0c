"""Gain schedules and the online payload estimate in the panel, in headless Chromium against a real pamlab serve:
a run from the run form on a stored schedule with the estimate ticked, and a sweep at two payloads stored as a
schedule from the Tuning view. Screenshots in reports/screenshots/run-form-schedule.png and tuning-schedule.png."""

from __future__ import annotations

import re
from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, expect

from tests.app.conftest import Server, start_server, stop_server
from tests.static.test_panel import (  # noqa: F401 - the browser fixture
    SHOTS,
    browser,
    click_start,
    close_pages,
    current_run,
    no_page_errors,
    sign_in,
    stop_reset,
)

# ff+pid scheduled on k_p alone: 4 at 10 kg, 8 at 40 kg; a run typed at 23 kg starts between them
POINTS = [{"payload_kg": 10.0, "gains": {"k_p": 4.0}}, {"payload_kg": 40.0, "gains": {"k_p": 8.0}}]
TYPED_KG = 23.0
K_P_AT_TYPED = 4.0 + (8.0 - 4.0) * (TYPED_KG - 10.0) / (40.0 - 10.0)


@pytest.fixture(scope="module")
def schedule_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("schedule-panel")
    mp = pytest.MonkeyPatch()
    mp.setenv("PAMLAB_DASK_WORKERS", "1")  # a sweep of 8 runs; the other core stays with the control loop
    srv = start_server(f"sqlite:///{tmp / 'pamlab.db'}", tmp / "serve.log", tuning_cluster=True)
    mp.undo()
    admin = srv.client(srv.token())
    srv.add_user(admin, "olga", "operator")
    srv.add_user(admin, "vera", "viewer")
    yield srv
    stop_server(srv)


def test_a_run_on_a_stored_schedule_and_the_estimate(browser: Browser, schedule_server: Server):  # noqa: F811
    admin = schedule_server.client(schedule_server.token())
    stored = admin.post(
        "/api/tuning/schedules", json={"name": "kp-by-payload", "controller": "ff+pid", "points": POINTS}
    )
    assert stored.status_code == 201, stored.text
    version = stored.json()["version"]
    label = f"schedule “kp-by-payload” v{version}"

    page = sign_in(browser, schedule_server, "olga")
    page.fill("[data-testid=payload]", str(TYPED_KG))
    page.select_option("[data-testid=run-controller]", "ff+pid")
    # the fixed-gain sources stay as they were, the schedule is offered beside them, never chosen by itself
    expect(page.get_by_test_id("run-gains-hint")).to_contain_text("The run uses exactly these gains")
    expect(page.get_by_test_id("run-gains")).to_be_visible()
    page.select_option("[data-testid=run-gains-source]", label=label)
    # the schedule's points instead of the gains table, read-only, and what the run will read
    expect(page.get_by_test_id("run-gains")).to_be_hidden()
    expect(page.get_by_test_id("run-schedule")).to_be_visible()
    expect(page.get_by_test_id("run-schedule")).to_contain_text("10.0 kg")
    expect(page.get_by_test_id("run-schedule")).to_contain_text("40.0 kg")
    expect(page.get_by_test_id("run-schedule-k_p-0")).to_have_text("4")
    expect(page.get_by_test_id("run-schedule-k_p-1")).to_have_text("8")
    expect(page.get_by_test_id("run-schedule-integral_limit_v-0")).to_have_text("off")
    assert page.locator("#run-schedule input").count() == 0
    hint = page.get_by_test_id("run-gains-hint")
    expect(hint).to_contain_text(f"The gains follow the payload: {label} of ff+pid")
    expect(hint).to_contain_text("reads the typed 23.0 kg all run (no online estimate)")
    page.check("[data-testid=run-feed-estimate]")
    expect(hint).to_contain_text("once the online payload estimate is confident, the gains follow it")
    page.screenshot(path=str(SHOTS / "run-form-schedule.png"))

    with page.expect_request(lambda r: r.method == "POST" and r.url.endswith("/api/runs")) as sent:
        click_start(page)
    run_id = current_run(page)
    body = sent.value.post_data_json
    assert body["schedule"] == {"name": "kp-by-payload", "version": version}
    assert body["feed_payload_estimate"] is True and body["gains"] == {}
    expect(page.get_by_test_id("message-ok").last).to_contain_text(f"with {label}, on the online payload estimate")
    stop_reset(page)

    run = admin.get(f"/api/runs/{run_id}").json()
    assert run["controller"] == "ff+pid" and run["payload_kg"] == TYPED_KG
    # the run record names its schedule (the version it resolved to) and the estimate option
    assert run["schedule"] == {"name": "kp-by-payload", "version": version}
    assert run["feed_payload_estimate"] is True
    # the loop started on the schedule's gains at the typed payload, not on any fixed source's k_p (5 or 8)
    started = next(e for e in run["events"] if e["kind"] == "run_started")
    assert started["data"]["gains"]["k_p"] == pytest.approx(K_P_AT_TYPED)
    # and the service's record of the request it created the run from
    audit = admin.get("/api/audit", params={"limit": 100}).json()
    start = next(a for a in audit if a["action"] == "start_run" and a["request"].get("run_id") == run_id)
    assert start["outcome"] == "applied", start
    assert start["request"]["schedule"] == {"name": "kp-by-payload", "version": version}
    assert start["request"]["feed_payload_estimate"] is True

    # the run page shows the gains the loop started with, the schedule and the estimate option
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{run_id}']").click()
    expect(page.get_by_test_id("used-gain-k_p")).to_have_text(f"{K_P_AT_TYPED:.6g}", timeout=10_000)
    options = page.get_by_test_id("run-options")
    expect(options).to_contain_text(f"gains: {label}, following the payload")
    expect(options).to_contain_text("payload: the online estimate (typed 23.0 kg)")
    # whether the schedule moved them depends on when the estimate became confident: the page says which
    expect(page.get_by_test_id("run-gains-used")).to_contain_text(
        re.compile(r"then moved by its schedule \d+ times? \(see the events\)|its schedule did not move them")
    )
    page.screenshot(path=str(SHOTS / "run-page-schedule.png"), full_page=True)

    # back to fixed gains: the table returns and the run says so
    page.click("#tabs button[data-view=control]")
    page.select_option("[data-testid=run-gains-source]", "defaults")
    expect(page.get_by_test_id("run-gains")).to_be_visible()
    expect(page.get_by_test_id("run-schedule")).to_be_hidden()
    expect(hint).to_contain_text("The run uses exactly these gains: the defaults of ff+pid.")
    expect(hint).to_contain_text("The feedforward uses the online payload estimate instead of the typed 23.0 kg")
    no_page_errors(page)
    page.close()


def test_a_sweep_at_two_payloads_stored_as_a_schedule(browser: Browser, schedule_server: Server):  # noqa: F811
    page = sign_in(browser, schedule_server, "olga")
    page.click("[data-testid=tab-tuning]")
    expect(page.locator("#tuning")).to_be_visible()
    page.select_option("[data-testid=tune-controller]", "fuzzy")
    page.fill("input[name=n0]", "2")
    page.fill("input[name=n1]", "2")
    page.fill("[data-testid=tune-payloads]", "10, 40")
    expect(page.get_by_test_id("tune-schedule")).to_be_disabled()
    page.click("[data-testid=tune-start]")
    expect(page.get_by_test_id("tune-progress")).to_contain_text("completed", timeout=120_000)
    expect(page.get_by_test_id("tune-best")).to_contain_text("40 kg")
    button = page.get_by_test_id("tune-schedule")
    expect(button).to_be_enabled()
    result = page.get_by_test_id("tune-schedule-result")
    # a bad name: the API's reason, nothing stored
    page.fill("[data-testid=tune-schedule-name]", "fuzzy/payload")
    button.click()
    expect(result).to_contain_text("name: String should match pattern")
    expect(result).to_have_class("error")
    page.fill("[data-testid=tune-schedule-name]", "fuzzy-by-payload")
    button.click()
    expect(result).to_contain_text("stored as schedule “fuzzy-by-payload” v1: fuzzy at 10.0, 40.0 kg")
    button.click()  # each save is a new version
    expect(result).to_contain_text("stored as schedule “fuzzy-by-payload” v2")
    # its check against the best fixed gains, once the cluster has run it: where it loses, as the API says
    check_text = page.get_by_test_id("tune-schedule-check-text")
    expect(check_text).not_to_contain_text("being checked", timeout=120_000)
    client = schedule_server.client(schedule_server.token())
    check = client.get("/api/tuning/schedules/fuzzy-by-payload").json()[-1]["check"]
    expect(check_text).to_contain_text(check["summary"])
    expect(page.locator("#tune-schedule-losses tr[data-testid^=schedule-loss-]")).to_have_count(len(check["losses_kg"]))
    # with add_knots the save adds knots where it lost, and says where
    page.check("[data-testid=tune-add-knots]")
    with page.expect_request(lambda r: r.method == "POST" and r.url.endswith("/api/tuning/schedules")) as sent:
        button.click()
    assert sent.value.post_data_json["add_knots"] is True
    expect(result).to_contain_text("stored as schedule “fuzzy-by-payload” v3", timeout=120_000)
    knotted = client.get("/api/tuning/schedules/fuzzy-by-payload").json()[-1]
    assert knotted["check"]["status"] == "checked", knotted["check"]
    expect(check_text).to_contain_text(knotted["check"]["summary"])
    if knotted["check"]["added_knots_kg"]:
        expect(check_text).to_contain_text(
            f"Knots added at {', '.join(f'{m:g}' for m in knotted['check']['added_knots_kg'])} kg"
        )
    page.uncheck("[data-testid=tune-add-knots]")
    page.screenshot(path=str(SHOTS / "tuning-schedule.png"), full_page=True)

    job = client.get(f"/api/tuning/{client.get('/api/tuning').json()['jobs'][0]['id']}").json()
    versions = client.get("/api/tuning/schedules/fuzzy-by-payload").json()
    assert [v["version"] for v in versions] == [1, 2, 3]
    assert versions[1]["payloads_kg"] == [10.0, 40.0] and versions[1]["source_job_id"] == job["id"]
    best = {p["payload_kg"]: p["best"]["j"]["gains"] for p in job["result"]["per_payload"]}
    for payload, gains in zip(versions[1]["payloads_kg"], versions[1]["gains"], strict=True):
        for name, value in best[payload].items():
            assert gains[name] == pytest.approx(value)

    # the run form offers the new version for fuzzy at once
    page.click("#tabs button[data-view=control]")
    page.select_option("[data-testid=run-controller]", "fuzzy")
    page.select_option("[data-testid=run-gains-source]", label="schedule “fuzzy-by-payload” v3")
    expect(page.get_by_test_id("run-schedule")).to_contain_text("40.0 kg")
    no_page_errors(page)
    page.close()

    # a viewer sees the job and the schedules, and may store and choose nothing
    page = sign_in(browser, schedule_server, "vera")
    expect(page.get_by_test_id("run-feed-estimate")).to_be_disabled()
    expect(page.get_by_test_id("run-gains-source")).to_be_disabled()
    page.click("[data-testid=tab-tuning]")
    page.locator(f"#tune-jobs tr[data-job='{job['id']}']").click()
    expect(page.get_by_test_id("tune-progress")).to_contain_text("completed")
    expect(page.get_by_test_id("tune-schedule")).to_be_disabled()
    expect(page.get_by_test_id("tune-schedule-name")).to_be_disabled()
    assert "viewer" in (page.get_by_test_id("tune-schedule").get_attribute("title") or "")
    no_page_errors(page)
    page.close()
