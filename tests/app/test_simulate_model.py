"""`pamlab simulate --model NAME[:VERSION]`: a stored plant model from the database (app/cli/simulate.py)."""

import json

import pytest

from app.cli import main
from app.db.engine import make_engine, migrate, session_factory
from app.db.plant_models import PlantModel

SHORT = ["--rest-s", "0.5", "--lift-s", "3", "--hold-s", "0.5", "--return-s", "3", "--final-rest-s", "0.5"]
SLOW_ARM = {"arm": {"viscous_nms": 40.0}, "muscle_force_scale": 0.8}


@pytest.fixture
def url(tmp_path):
    url = f"sqlite:///{tmp_path / 'models.db'}"
    migrate(url)
    sessions = session_factory(make_engine(url))
    with sessions.begin() as session:
        common = {"base": "paper-sim", "requested": {}, "runs": {}, "created_by": "test"}
        session.add(PlantModel(name="arm", version=1, status="done", overrides=SLOW_ARM, **common))
        session.add(PlantModel(name="arm", version=2, status="done", overrides={}, **common))
        session.add(PlantModel(name="arm", version=3, status="running", **common))
    return url


def _simulate(capsys, *extra):
    main(["simulate", "--controller", "ff+pid", "--payload-kg", "23", *SHORT, "--json", *extra])
    return json.loads(capsys.readouterr().out)


def test_a_stored_model_is_simulated_by_version_and_the_newest_fit_by_default(capsys, url):
    v1 = _simulate(capsys, "--model", "arm:1", "--database-url", url)
    assert v1["model"] == {"name": "arm", "version": 1, "base": "paper-sim", "overrides": SLOW_ARM}
    newest = _simulate(capsys, "--model", "arm", "--database-url", url)
    assert newest["model"]["version"] == 2  # 3 is still running
    preset = _simulate(capsys, "--plant", "paper-sim")
    # version 2 has no overrides: paper-sim itself, to the bit; version 1 is another plant
    assert newest["rms_error_deg"] == preset["rms_error_deg"]
    assert abs(v1["rms_error_deg"] - preset["rms_error_deg"]) > 0.05, (v1, preset)


@pytest.mark.parametrize(
    ("ref", "needle"),
    [
        ("moon", "'moon' is neither a preset"),
        ("arm:7", "model arm has no version 7"),
        ("arm:3", "version 3 is running"),
        ("arm:x", "whole number"),
        ("arm:0", "whole number"),
        (":1", "name the model"),
    ],
)
def test_an_unknown_model_or_version_exits_2_with_the_reason(capsys, url, ref, needle):
    with pytest.raises(SystemExit) as caught:
        main(["simulate", "--controller", "pid", "--payload-kg", "0", *SHORT, "--model", ref, "--database-url", url])
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "--model" in err, err


def test_a_model_and_a_plant_file_together_exit_2(capsys, url, tmp_path):
    path = tmp_path / "p.json"
    path.write_text("{}")
    with pytest.raises(SystemExit) as caught:
        main(
            [
                "simulate",
                "--controller",
                "pid",
                "--payload-kg",
                "0",
                *SHORT,
                "--model",
                "arm",
                "--database-url",
                url,
                "--plant-file",
                str(path),
            ]
        )
    assert caught.value.code == 2 and "not both" in capsys.readouterr().err
