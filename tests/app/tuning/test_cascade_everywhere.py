"""The cascade controller is first class where the paper's five are: `pamlab simulate`, the API's schemas
(the panel and the fuzzer read them), tuning jobs from the command line, gain schedules."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from pydantic import TypeAdapter, ValidationError

from app.cli import main
from app.schemas.api import RunCreateIn
from app.schemas.gains import CONTROLLER_GAINS, CONTROLLER_NAMES
from app.schemas.tuning import TuningSpec
from app.tuning.cli import CONTROLLER_CHOICES
from app.tuning.spec import plan
from pamcore.controllers import CONTROLLERS
from pamcore.controllers.gains import CascadeGains
from pamcore.gain_schedule import GainSchedule
from tests.app.tuning.conftest import SHORT


def test_every_controller_is_named_in_the_api_and_the_tuning_cli():
    assert set(CONTROLLER_NAMES) == set(CONTROLLERS) == set(CONTROLLER_CHOICES)
    assert {"bandwidth_hz", "pressure_gain", "adaptation"} <= set(CONTROLLER_GAINS["cascade"].__annotations__)


def test_a_run_body_takes_the_cascade_gains_within_their_bounds():
    body = TypeAdapter(RunCreateIn)
    run = body.validate_python({"controller": "cascade", "payload_kg": 23, "gains": {"bandwidth_hz": 1.2}})
    assert run.gains == {"bandwidth_hz": 1.2}
    with pytest.raises(ValidationError) as refused:
        body.validate_python({"controller": "cascade", "payload_kg": 23, "gains": {"bandwidth_hz": 50}})
    assert "bandwidth_hz" in str(refused.value)
    with pytest.raises(ValidationError):
        body.validate_python({"controller": "cascade", "payload_kg": 23, "gains": {"k_p": 1.0}})


def test_simulate_from_the_command_line(capsys):
    main(["simulate", "--controller", "cascade", "--payload-kg", "45", "--gain", "damping=1.0", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert out["controller"] == "cascade" and out["gains"]["bandwidth_hz"] == 1.6
    assert out["rms_error_deg"] == pytest.approx(0.29, abs=0.1)  # ff+fuzzy: 2.06


def test_a_tuning_plan_checks_the_cascade_axes():
    spec = TuningSpec.model_validate(
        {"controller": "cascade", "gains": [{"name": "bandwidth_hz", "low": 1.0, "high": 2.0, "points": 3}]}
    )
    assert plan(spec).runs_total == 3
    from app.services.errors import Invalid

    with pytest.raises(Invalid, match="outside the gain's own bounds"):
        plan(TuningSpec.model_validate({"controller": "cascade", "gains": [{"name": "damping", "low": 0, "high": 9}]}))


def test_a_grid_job_from_the_command_line(db_url):
    args = ["--controller", "cascade", "--gain", "bandwidth_hz=1.2:1.6:2", "--payloads", "23"]
    args += ["--trajectory-json", json.dumps(SHORT), "--database-url", db_url, "--points", "--json"]
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "tune", *args], capture_output=True, text=True, timeout=300, check=False
    )
    assert out.returncode == 0, out.stderr
    job = json.loads(out.stdout)
    assert job["status"] == "completed" and len(job["points"]) == 2
    assert {p["gains"]["bandwidth_hz"] for p in job["points"]} == {1.2, 1.6}


def test_a_gain_schedule_interpolates_cascade_gains():
    schedule = GainSchedule(payloads_kg=(0.0, 45.0), gains=(CascadeGains(bandwidth_hz=1.2), CascadeGains()))
    assert schedule.at(22.5).bandwidth_hz == pytest.approx(1.4)
