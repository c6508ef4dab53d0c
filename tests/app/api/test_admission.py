"""Admission by simulation over HTTP: POST /api/runs refuses a run the model says moves the arm too fast,
with the prediction, storing nothing; the preview shows the prediction and a planned trajectory's moves."""

from __future__ import annotations

import pytest

from tests.app.conftest import Server

pytestmark = pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)

TOO_FAST = {"payload_kg": 34, "controller": "ff+pid", "trajectory": {"kind": "lift-hold-return"}}
PLANNED = {"kind": "planned", "payload_kg": 23, "max_rate_deg_s": 8.0}


def test_a_run_predicted_too_fast_is_refused_and_a_planned_one_runs(server: Server):
    admin = server.client(server.token())
    refused = admin.post("/api/runs", json=TOO_FAST)
    assert refused.status_code == 422, refused.text
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "trajectory"] and "predicted peak speed" in error["msg"]
    prediction = error["ctx"]["prediction"]
    assert prediction["peak_speed_deg_s"] > prediction["speed_limit_deg_s"] == pytest.approx(33.0)
    assert prediction["plant"] == "paper-sim" and prediction["controller"] == "ff+pid"
    assert 1.0 < prediction["rms_error_deg"] < prediction["max_error_deg"]
    assert admin.get("/api/runs").json()["total"] == 0  # nothing stored
    audit = admin.get("/api/audit", params={"action": "start_run"}).json()
    assert [a["outcome"] for a in audit] == ["invalid"]

    # the preview says the same before the operator presses start
    preview = admin.post(
        "/api/trajectory/preview",
        json={"trajectory": TOO_FAST["trajectory"], "controller": "ff+pid", "payload_kg": 34},
    )
    assert preview.status_code == 200, preview.text
    said = preview.json()["prediction"]
    assert not said["admitted"] and said["peak_speed_deg_s"] == pytest.approx(prediction["peak_speed_deg_s"])
    assert preview.json()["plan"] is None
    plain = admin.post("/api/trajectory/preview", json={"trajectory": TOO_FAST["trajectory"]}).json()
    assert plain["prediction"] is None  # no controller named: the reference alone, as before

    # a planned lift at 8 deg/s for the same controller: its moves, its prediction, admitted, and it starts
    planned = admin.post("/api/trajectory/preview", json={"trajectory": PLANNED, "controller": "ff+pid"}).json()
    assert planned["plan"]["lift_rate_deg_s"] == pytest.approx(8.0) and planned["plan"]["binding_lift"] == "rate"
    assert planned["prediction"]["admitted"] and planned["prediction"]["payload_kg"] == 23
    assert planned["prediction"]["peak_speed_deg_s"] <= 33.0
    assert [p["name"] for p in planned["phases"]] == ["rest", "lift", "hold", "return", "final_rest"]
    started = admin.post("/api/runs", json={"payload_kg": 23, "controller": "ff+pid", "trajectory": PLANNED})
    assert started.status_code == 201, started.text
    assert started.json()["trajectory"]["kind"] == "planned"
    assert admin.post(f"/api/runs/{started.json()['id']}/stop").status_code == 200

    # a plan for another payload than the run's, gains outside their bounds, a prediction without a payload
    wrong = admin.post("/api/runs", json={"payload_kg": 34, "controller": "ff+pid", "trajectory": PLANNED})
    assert wrong.status_code == 422 and wrong.json()["detail"][0]["loc"] == ["body", "trajectory", "payload_kg"]
    bad_gain = admin.post(
        "/api/trajectory/preview",
        json={"trajectory": PLANNED, "controller": "ff+pid", "gains": {"k_p": -1.0}},
    )
    assert bad_gain.status_code == 422 and bad_gain.json()["detail"][0]["loc"] == ["body", "gains", "k_p"]
    no_payload = admin.post(
        "/api/trajectory/preview", json={"trajectory": TOO_FAST["trajectory"], "controller": "ff+pid"}
    )
    assert no_payload.status_code == 422 and no_payload.json()["detail"][0]["loc"] == ["body", "payload_kg"]


# paper-sim, from the rest angle (10 deg): FF + PID's ramp to 60 deg at 10 deg/s at 23 kg rings up to 34 deg/s
# (tests/app/services/test_admission_ramps.py); the run itself, 60 -> 70 deg at 1 deg/s, is admitted
POSITIONED = {
    "payload_kg": 23,
    "controller": "ff+pid",
    "trajectory": {
        "kind": "lift-hold-return",
        "rest_angle_deg": 60,
        "hold_angle_deg": 70,
        "rest_s": 2,
        "lift_s": 10,
        "hold_s": 2,
        "return_s": 10,
        "final_rest_s": 2,
    },
}


def test_a_positioning_ramp_and_a_move_are_admitted_by_simulation(server: Server):
    admin = server.client(server.token())
    refused = admin.post("/api/runs", json={**POSITIONED, "position_rate_deg_s": 10.0})
    assert refused.status_code == 422, refused.text
    (error,) = refused.json()["detail"]
    assert error["loc"] == ["body", "position_rate_deg_s"] and "positioning ramp" in error["msg"]
    prediction = error["ctx"]["prediction"]
    assert prediction["controller"] == "ff+pid" and prediction["payload_kg"] == 23
    assert prediction["peak_speed_deg_s"] > prediction["speed_limit_deg_s"]
    assert admin.get("/api/runs").json()["total"] == 0
    # the same run brought there at 5 deg/s is admitted and starts POSITIONING
    slower = admin.post("/api/runs", json={**POSITIONED, "position_rate_deg_s": 5.0})
    assert slower.status_code == 201, slower.text
    assert admin.post(f"/api/runs/{slower.json()['id']}/stop").status_code == 200
    audit = admin.get("/api/audit", params={"action": "start_run"}).json()
    assert "invalid" in [a["outcome"] for a in audit]
