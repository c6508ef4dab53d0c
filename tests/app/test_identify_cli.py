"""`pamlab identify` from a runs file and from the service's database (app/identify_cli.py)."""

import json

import numpy as np
import pytest

from app.cli import main
from app.control.shared.ring import FIELDS, INDEX
from pamcore.controllers import make_controller
from pamcore.identify import plant_for
from pamcore.plant import default_plant
from pamcore.plant_file import plant_with_overrides
from pamcore.sim import simulate
from pamcore.trajectory import lift_hold_return

LIFT = lift_hold_return(
    rest_deg=10.0, hold_deg=50.0, rest_s=0.3, lift_s=1.5, hold_s=0.5, return_s=1.5, final_rest_s=0.2
)
TRUTH = {"muscle_force_scale": 0.85, "low_pressure_deficit_pa": 120e3}
FIT = "muscle_force_scale,low_pressure_deficit_pa"


@pytest.fixture(scope="module")
def recorded():
    hidden = plant_for(default_plant(), TRUTH)
    return {
        k + 1: simulate(make_controller("ff+pid"), LIFT, m, plant=hidden, seed=k)
        for k, m in enumerate((0.0, 30.0, 15.0))
    }


def _runs_file(tmp_path, recorded):
    runs = [
        {
            "id": run_id,
            "t_s": r.t.tolist(),
            "u_v": r.u.tolist(),
            "theta_measured_deg": np.degrees(r.theta_measured).tolist(),
            "pressure_measured_kpa": (r.pressure_measured / 1e3).tolist(),
            "payload_kg": r.payload_kg.tolist(),
        }
        for run_id, r in recorded.items()
    ]
    path = tmp_path / "runs.json"
    path.write_text(json.dumps({"runs": runs}))
    return path


def _identify(capsys, *args):
    main(["identify", *args, "--runs", "1,2", "--holdout", "3", "--parameters", FIT, "--starts", "1", "--json"])
    return json.loads(capsys.readouterr().out)


def _check(out):
    assert out["identifiable"] == {"muscle_force_scale": True, "low_pressure_deficit_pa": True}
    for name, value in TRUTH.items():
        low, high = out["intervals"][name]
        assert low <= value <= high
    assert out["fit"]["holdout_angle_rms_deg"] <= 0.5
    assert out["fit"]["holdout_pressure_rms_kpa"] <= 10.0
    assert out["fit"]["holdout_angle_rms_deg"] <= 0.5 * out["fit"]["base_holdout_angle_rms_deg"]


def test_identify_from_a_runs_file_writes_a_plant_file(capsys, tmp_path, recorded):
    model = tmp_path / "model.json"
    out = _identify(capsys, "--runs-file", str(_runs_file(tmp_path, recorded)), "--out", str(model))
    _check(out)
    overrides = json.loads(model.read_text())
    assert overrides == out["overrides"]
    plant = plant_with_overrides(default_plant(), overrides)
    assert plant.muscle_force_scale == pytest.approx(out["parameters"]["muscle_force_scale"])


def test_identify_from_the_database(capsys, tmp_path, recorded):
    from app.db import models as m
    from app.db.engine import make_engine, migrate, session_factory
    from app.services.recorder import chunk

    url = f"sqlite:///{tmp_path / 'pamlab.db'}"
    migrate(url)
    engine = make_engine(url)
    tick = 1000  # runs start mid-way through the control process's life, as on the service
    with session_factory(engine)() as session:
        for run_id, r in recorded.items():
            rows = np.zeros((r.t.size, len(FIELDS)))
            rows[:, INDEX["tick"]] = tick + np.arange(r.t.size)
            rows[:, INDEX["t"]] = rows[:, INDEX["tick"]] * 1e-3
            rows[:, INDEX["run_id"]] = run_id
            rows[:, INDEX["theta"]] = r.theta_measured
            rows[:, INDEX["pressure"]] = r.pressure_measured
            rows[:, INDEX["u"]] = r.u
            rows[:, INDEX["payload_kg"]] = r.payload_kg
            session.add(
                m.Run(
                    id=run_id,
                    status="completed",
                    operator="test",
                    controller="ff+pid",
                    gains={},
                    trajectory={},
                    payload_kg=float(r.payload_kg[0]),
                    start_tick=tick,
                    end_tick=tick + r.t.size - 1,
                    sample_count=r.t.size,
                )
            )
            session.flush()
            for start in range(0, r.t.size, 1000):  # stored in chunks, as the recorder flushes them
                session.add(chunk(run_id, rows[start : start + 1000]))
            tick += r.t.size + 500
        session.add(
            m.Run(id=9, status="failed", operator="test", controller="pid", gains={}, trajectory={}, payload_kg=0.0)
        )
        session.commit()
    engine.dispose()
    _check(_identify(capsys, "--db", url))
    for args, needle in (
        (["--runs", "1,77", "--holdout", "3"], "--runs: no run 77 in the database"),
        (["--runs", "1,9", "--holdout", "3"], "--runs: run 9 has no recorded samples"),
    ):
        with pytest.raises(SystemExit) as exit_:
            main(["identify", "--db", url, *args])
        assert exit_.value.code == 2
        assert needle in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--runs", "1,2", "--holdout", "2"], "--holdout: run 2 is also in --runs"),
        (["--runs", "1,5", "--holdout", "3"], "--runs: no run 5 in"),
        (["--runs", "1", "--holdout", "3", "--parameters", "friction"], "--parameters: 'friction' is not one of"),
        (["--runs", "1", "--holdout", "3", "--starts", "0"], "--starts: 0 is outside 1-50"),
        (["--runs", "one", "--holdout", "3"], "is not a comma-separated list of run ids"),
    ],
)
def test_bad_input_exits_2(capsys, tmp_path, recorded, args, needle):
    with pytest.raises(SystemExit) as exit_:
        main(["identify", "--runs-file", str(_runs_file(tmp_path, recorded)), *args])
    assert exit_.value.code == 2
    assert needle in capsys.readouterr().err


def test_a_bad_runs_file_exits_2(capsys, tmp_path):
    path = tmp_path / "runs.json"
    for text, needle in (
        ('{"runs": [{"id": 1, "t_s": [0, NaN]}]}', "--runs-file: cannot read"),
        ('{"runs": [{"id": 1, "t_s": "0"}]}', "--runs-file: run 1.t_s: must be a list of numbers"),
        ("[]", '--runs-file: must be a JSON object {"runs": [...]}'),
    ):
        path.write_text(text)
        with pytest.raises(SystemExit) as exit_:
            main(["identify", "--runs-file", str(path), "--runs", "1", "--holdout", "2"])
        assert exit_.value.code == 2
        assert needle in capsys.readouterr().err


def test_a_database_that_is_not_there_exits_2(capsys, tmp_path):
    empty = tmp_path / "empty.db"
    empty.write_bytes(b"")
    for url, needle in (
        (f"sqlite:///{tmp_path / 'missing.db'}", "--db: no database file"),
        (f"sqlite:///{empty}", "--db: cannot read runs there (a pamlab database?)"),
        ("not a url", "--db: not a database URL"),
    ):
        with pytest.raises(SystemExit) as exit_:
            main(["identify", "--db", url, "--runs", "1", "--holdout", "2"])
        assert exit_.value.code == 2
        assert needle in capsys.readouterr().err
    assert not (tmp_path / "missing.db").exists()
