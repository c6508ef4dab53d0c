"""A recorded run replayed on a stored plant model from its run page (issue 21 item 5): the model and one of
its versions chosen in the replay form, the replay run on that version's plant, and the overlay naming the
model and the version it ran on. The models are stored as a finished fit leaves them (rows of
`plant_models`, done, with their overrides): a fit itself is tested in tests/app/api/test_models.py."""

# ruff: noqa: F811 - the browser fixture, imported from test_panel.py, is every test's argument

from __future__ import annotations

from collections.abc import Iterator

import pytest
from playwright.sync_api import Browser, expect

from app.db.engine import make_engine, session_factory
from app.db.plant_models import PlantModel
from tests.app.conftest import Server, start_server, stop_server
from tests.static.test_panel import OPEN_PAGES, browser, close_pages, no_page_errors, sign_in  # noqa: F401
from tests.static.test_run_tools import Answers
from tests.support.wait import wait_for

# 4 s, 10 -> 30 deg (the arm is at 10 deg after the start): admitted for ff+fuzzy at 23 kg, and it completes
RUN = {
    "payload_kg": 23,
    "controller": "ff+fuzzy",
    "trajectory": {"kind": "lift-hold-return", "hold_angle_deg": 30, "rest_s": 0.3, "lift_s": 3, "hold_s": 0.5}
    | {"return_s": 3, "final_rest_s": 0.3},
}
# two versions of one model, far enough apart that their replays differ (tests/app/services/test_twin_residuals.py)
VERSIONS = {1: {"arm": {"viscous_nms": 28.0}, "muscle_force_scale": 0.76}, 2: {"muscle_force_scale": 1.1}}


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, int]]:
    """A served panel with a completed run and the model "arm" at versions 1 and 2 (done) and 3 (failed)."""
    tmp = tmp_path_factory.mktemp("replay-model")
    srv = start_server(f"sqlite:///{tmp / 'pamlab.db'}", tmp / "serve.log")
    admin = srv.client(srv.token())
    srv.add_user(admin, "olga", "operator")
    created = admin.post("/api/runs", json=RUN)
    assert created.status_code == 201, created.text
    run_id = int(created.json()["id"])
    run = wait_for(
        lambda: (r := admin.get(f"/api/runs/{run_id}").json())["status"] not in ("pending", "running") and r, 60.0, 0.2
    )
    assert run["status"] == "completed", run
    engine = make_engine(srv.database_url)
    with session_factory(engine).begin() as session:
        common = {"name": "arm", "base": "paper-sim", "requested": {}, "runs": {"fit": [run_id]}, "created_by": "olga"}
        for version, overrides in VERSIONS.items():
            session.add(PlantModel(version=version, status="done", overrides=overrides, **common))
        session.add(PlantModel(version=3, status="failed", error="the fit did not converge", **common))
    engine.dispose()
    yield srv, run_id
    stop_server(srv)


def test_a_run_replays_on_a_stored_models_version_from_its_page(browser: Browser, stored: tuple[Server, int]):
    srv, source = stored
    page = sign_in(browser, srv, "olga", (1280, 720))
    answers = Answers(page)  # every answer from here on: none an error (issue 24)
    page.click("#tabs button[data-view=history]")
    page.locator(f"#runs tbody tr[data-id='{source}']").click()
    expect(page.get_by_test_id("replay-controller")).to_have_value("ff+fuzzy", timeout=10_000)
    page.select_option("[data-testid=replay-model]", "model:arm")
    version = page.get_by_test_id("replay-version")
    expect(version).to_be_visible()
    expect(version.locator("option")).to_have_count(4, timeout=10_000)  # newest fitted, v3, v2, v1
    assert version.locator("option[value='3']").is_disabled()  # failed: no fit to replay on
    page.select_option("[data-testid=replay-version]", "1")
    with page.expect_response(lambda r: r.url.endswith(f"/api/runs/{source}/replay")) as answer:
        page.click("[data-testid=replay-start]")
    assert answer.value.status == 201, answer.value.text()
    made = answer.value.json()
    assert answer.value.request.post_data_json["model"] == {"name": "arm", "version": 1}
    assert made["source_run_id"] == source and made["status"] == "completed"
    assert made["status_reason"] == f"replay of run {source} on arm v1"  # the run list and its page say it too
    expect(page.get_by_test_id("run-plot-replay").locator(".uplot")).to_be_visible(timeout=10_000)
    expect(page.get_by_test_id("replay-note")).to_contain_text("model arm v1 (paper-sim)")
    replayed = page.get_by_test_id(f"replay-metrics-{made['id']}")
    expect(replayed).to_contain_text(f"{made['metrics']['rms_error_deg']:.2f}")
    # run on version 1's plant: the same replay on version 2 and on paper-sim track differently
    client = srv.client(srv.token())
    rms = {"arm v1": made["metrics"]["rms_error_deg"]}
    for name, model in (("arm v2", {"name": "arm", "version": 2}), ("paper-sim", {"name": "paper-sim"})):
        other = client.post(
            f"/api/runs/{source}/replay", json={"controller": "ff+fuzzy", "gains": made["gains"], "model": model}
        )
        assert other.status_code == 201, other.text
        rms[name] = other.json()["metrics"]["rms_error_deg"]
    assert abs(rms["arm v1"] - rms["arm v2"]) > 1e-3 and abs(rms["arm v1"] - rms["paper-sim"]) > 1e-3, rms
    answers.settled()
    assert answers.bad == [], answers.bad
    no_page_errors(page)
