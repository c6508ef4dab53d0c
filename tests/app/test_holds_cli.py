"""`pamlab payload-holds` (app/holds_cli.py): a rig's calibration holds found in its own recorded runs, in
the file the control process calibrates the Modbus rig's payload estimate on."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from app.cli import main
from app.control.drivers.modbus import ModbusSettings, capabilities
from app.control.proc.adaptive import rig_estimator_params
from app.rig.payload_holds import load_holds
from app.schemas.motion import LiftHoldReturnSpec
from pamcore.controllers import make_controller
from pamcore.plant import default_plant
from pamcore.sim import simulate
from pamcore.trajectory import PayloadSchedule
from tests.app.services.twin_support import DT, database, store_run


def _lift(hold_angle_deg: float) -> LiftHoldReturnSpec:
    return LiftHoldReturnSpec(
        rest_angle_deg=10.0, hold_angle_deg=hold_angle_deg, rest_s=0.5, lift_s=4.0, hold_s=9.0, return_s=4.0,
        final_rest_s=0.5,
    )  # fmt: skip


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, dict[str, int]]:
    """Runs with known payloads on paper-sim, and one under PID alone, whose hold is a limit cycle."""
    tmp = tmp_path_factory.mktemp("holds")
    sessions = database(tmp)
    ids = {}
    for controller, angle, payload in [
        ("ff+pid", 40.0, 0.0),
        ("ff+pid", 80.0, 0.0),
        ("ff+pid", 40.0, 30.0),
        ("ff+pid", 80.0, 30.0),
        ("pid", 60.0, 30.0),
    ]:
        spec = _lift(angle)
        schedule = PayloadSchedule(payload)
        result = simulate(make_controller(controller), spec.to_pamcore(), schedule, plant=default_plant(), dt=DT)
        ids[f"{controller} {angle:g} {payload:g}"] = store_run(sessions, result, schedule, trajectory=spec)
    return f"sqlite:///{tmp / 'twin.db'}", ids


def test_holds_found_in_recorded_runs_calibrate_the_modbus_rig(runs, tmp_path: Path, capsys):
    url, ids = runs
    out = tmp_path / "holds.json"
    chosen = [ids[k] for k in ("ff+pid 40 0", "ff+pid 80 0", "ff+pid 40 30", "ff+pid 80 30", "pid 60 30")]
    main(["payload-holds", "--db", url, "--runs", ",".join(map(str, chosen)), "--out", str(out), "--json"])
    report = json.loads(capsys.readouterr().out)
    assert report["holds"] == 4
    assert report["per_run"] == {f"run {i}": (0 if i == ids["pid 60 30"] else 1) for i in chosen}
    assert report["payloads_kg"] == [0.0, 30.0]
    # what the control process fits from the file: paper-sim's muscles, 0.95 of the model's force and a
    # 90-kPa low-pressure deficit (docs/model.md §2.1)
    fitted = rig_estimator_params(capabilities(ModbusSettings(payload_holds_file=out)))
    assert fitted.force_scale == pytest.approx(0.95, abs=0.005)
    assert fitted.low_pressure_deficit_pa == pytest.approx(90e3, abs=10e3)
    assert report["force_scale"] == pytest.approx(fitted.force_scale)
    angles = sorted(math.degrees(h[0]) for h in load_holds(out))
    assert angles == pytest.approx([38.6, 38.6, 78.3, 78.3], abs=2.0)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--runs", "999"], "no run 999"),
        (["--runs", "PID"], "three holds or more"),
        (["--runs", "1,x"], "not a comma-separated list"),
    ],
)
def test_runs_that_cannot_calibrate_are_refused_and_write_nothing(runs, tmp_path: Path, capsys, argv, message):
    url, ids = runs
    argv = [a.replace("PID", str(ids["pid 60 30"])) for a in argv]
    out = tmp_path / "holds.json"
    with pytest.raises(SystemExit) as exited:
        main(["payload-holds", "--db", url, *argv, "--out", str(out)])
    assert exited.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()
