import csv
import json
import math

import pytest

from app.cli import main


def run_cli(capsys, *args):
    main(list(args))
    return capsys.readouterr().out


def test_statics_json_reproduces_the_reference_figures(capsys):
    out = json.loads(run_cli(capsys, "statics", "--payload-kg", "45", "--angle-deg", "90", "--json"))
    assert out["hold_pressure_kpa"] == pytest.approx(663, rel=0.02)
    assert out["torque_nm"] == pytest.approx(237.9, rel=1e-3)
    assert out["moment_arm_mm"] == pytest.approx(49.9, abs=0.1)
    assert out["contraction_pct"] == pytest.approx(15.3, abs=0.1)
    assert out["max_payload_kg"] == pytest.approx(59.4, rel=0.01)


def test_statics_at_zero_angle_is_strict_json(capsys):
    text = run_cli(capsys, "statics", "--payload-kg", "10", "--angle-deg", "0", "--json")
    assert json.loads(text)["max_payload_kg"] is None  # unbounded at 0 deg, not "Infinity"


def test_simulate_json_has_the_metrics_and_phases(capsys, tmp_path):
    csv_path = tmp_path / "run.csv"
    out = json.loads(
        run_cli(
            capsys,
            "simulate",
            "--controller",
            "ff+fuzzy",
            "--payload-kg",
            "23",
            "--gain",
            "k_m=1.0",
            "--payload-change",
            "12:30:2",
            "--out",
            str(csv_path),
            "--json",
        )
    )
    for key in ("rms_error_deg", "max_error_deg", "nu", "omega", "lag_s"):
        assert math.isfinite(out[key])
    assert set(out["phases"]) == {"rest", "lift", "hold", "return", "final_rest"}
    assert out["gains"]["k_m"] == 1.0
    assert 1.0 < out["rms_error_deg"] < 6.0
    with csv_path.open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 25_000
    assert float(rows[13_000]["payload_kg"]) == pytest.approx(23 + 7 * 0.5, abs=0.01)


def test_simulate_steps_and_waypoints(capsys):
    out = json.loads(
        run_cli(
            capsys,
            "simulate",
            "--controller",
            "pid",
            "--payload-kg",
            "11",
            "--trajectory",
            "steps",
            "--steps",
            "2:30,6:20",
            "--duration-s",
            "10",
            "--json",
        )
    )
    assert set(out["phases"]) == {"level_0", "level_1", "level_2"}
    out = json.loads(
        run_cli(
            capsys,
            "simulate",
            "--controller",
            "ff+pid",
            "--payload-kg",
            "11",
            "--trajectory",
            "waypoints",
            "--waypoints",
            "0:10,5:50,9:30",
            "--json",
        )
    )
    assert out["rms_error_deg"] < 10


@pytest.mark.parametrize(
    "args, needle",
    [
        (["statics", "--payload-kg", "nan", "--angle-deg", "90"], "not finite"),
        (["statics", "--payload-kg", "60", "--angle-deg", "90"], "--payload-kg"),
        (["statics", "--payload-kg", "10", "--angle-deg", "120"], "--angle-deg"),
        (["simulate", "--controller", "pid", "--payload-kg", "23", "--gain", "k_p=inf"], "not finite"),
        (["simulate", "--controller", "pid", "--payload-kg", "23", "--gain", "k_p=-1"], "k_p"),
        (["simulate", "--controller", "pid", "--payload-kg", "23", "--gain", "g1=0.4"], "not a gain"),
        (["simulate", "--controller", "nope", "--payload-kg", "23"], "invalid choice"),
        (
            ["simulate", "--controller", "pid", "--payload-kg", "23", "--hold-angle-deg", "130"],
            "hold_angle_deg",
        ),
        (["simulate", "--controller", "pid", "--payload-kg", "23", "--lift-s", "0.5"], "over the rig's limit"),
        (
            ["simulate", "--controller", "pid", "--payload-kg", "23", "--payload-change", "5:70:1"],
            "payload_kg",
        ),
        (["simulate", "--controller", "pid", "--payload-kg", "23", "--trajectory", "steps"], "--steps"),
    ],
)
def test_bad_arguments_exit_2_with_a_reason(capsys, args, needle):
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err


def test_reproduce_passes_its_plants_to_the_report(capsys, tmp_path, monkeypatch):
    # the report itself is tested in tests/app/report on the same study functions; here only the wiring
    import app.report.reproduce as reproduce

    seen = {}

    def fake(out, quick, sim_plant, rig_plant):
        seen.update(out=out, quick=quick, sim_plant=sim_plant, rig_plant=rig_plant)
        return out / "report.md"

    monkeypatch.setattr(reproduce, "write_report", fake)
    out = run_cli(capsys, "reproduce", "--out", str(tmp_path), "--quick", "--rig-plant", "paper-sim")
    assert seen == {"out": tmp_path, "quick": True, "sim_plant": "paper-sim", "rig_plant": "paper-sim"}
    assert "report.md" in out
    run_cli(capsys, "reproduce", "--out", str(tmp_path))
    assert seen["sim_plant"] == "paper-sim" and seen["rig_plant"] == "rig-like" and not seen["quick"]
    with pytest.raises(SystemExit) as exc:
        main(["reproduce", "--out", str(tmp_path), "--rig-plant", "rig"])
    assert exc.value.code == 2


def test_simulate_on_the_rig_like_plant_scores_the_measured_angle(capsys):
    args = ("simulate", "--controller", "ff+fuzzy", "--payload-kg", "23", "--gain", "k_m=0.5", "--json")
    paper = json.loads(run_cli(capsys, *args))
    rig = json.loads(run_cli(capsys, *args, "--plant", "rig-like"))
    assert paper["plant"] == "paper-sim" and rig["plant"] == "rig-like"
    assert paper["scored_on"] == "measured angle"
    # the measured angle carries the sensor's 0.15-deg steps and 0.1-deg noise: close to the truth, not equal
    assert paper["rms_error_deg"] != paper["true_angle"]["rms_error_deg"]
    assert paper["rms_error_deg"] == pytest.approx(paper["true_angle"]["rms_error_deg"], abs=0.1)
    assert math.isfinite(paper["start_delay_s"]) and -1.0 <= paper["lag_s"] <= 3.0
    # the larger low-pressure deficit leaves the arm further from the rest angle at the end
    assert abs(rig["phases"]["final_rest"]["steady_state_error_deg"]) > abs(
        paper["phases"]["final_rest"]["steady_state_error_deg"]
    )


def test_user_add(capsys, tmp_path, monkeypatch):
    from app.db.engine import make_engine, session_factory
    from app.services.users import UserService

    url = f"sqlite:///{tmp_path / 'users.db'}"
    monkeypatch.setenv("PAMLAB_NEW_USER_PASSWORD", "pilot-password")
    out = run_cli(capsys, "user", "add", "pia", "--role", "operator", "--database-url", url)
    assert "pia" in out
    principal = UserService(session_factory(make_engine(url))).authenticate("pia", "pilot-password")
    assert principal is not None and principal.role == "operator"
    with pytest.raises(SystemExit) as exc:
        main(["user", "add", "pia", "--role", "viewer", "--database-url", url])
    assert exc.value.code == 2 and "exists" in capsys.readouterr().err
    monkeypatch.setenv("PAMLAB_NEW_USER_PASSWORD", "short")
    with pytest.raises(SystemExit) as exc:
        main(["user", "add", "pio", "--role", "viewer", "--database-url", url])
    assert exc.value.code == 2


def test_simulate_the_default_lift_with_the_smooth_shape(capsys):
    # the quintic's peak of 26.3 deg/s is inside the rig's 30 deg/s, which the offline run shares
    out = json.loads(
        run_cli(capsys, "simulate", "--controller", "ff+pid", "--payload-kg", "23", "--shape", "smooth", "--json")
    )
    assert out["rms_error_deg"] < 4.0
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--controller", "pid", "--payload-kg", "23", "--shape", "smooth", "--lift-s", "4"])
    assert exc.value.code == 2 and "rig's limit" in capsys.readouterr().err


def test_user_set_password_is_the_way_back_in(capsys, tmp_path, monkeypatch):
    from app.db.engine import make_engine, session_factory
    from app.services.users import UserService

    url = f"sqlite:///{tmp_path / 'users.db'}"
    monkeypatch.setenv("PAMLAB_NEW_USER_PASSWORD", "forgotten-password")
    run_cli(capsys, "user", "add", "admin", "--role", "admin", "--database-url", url)
    monkeypatch.setenv("PAMLAB_NEW_USER_PASSWORD", "remembered-password")
    assert "changed" in run_cli(capsys, "user", "set-password", "admin", "--database-url", url)
    users = UserService(session_factory(make_engine(url)))
    assert users.authenticate("admin", "forgotten-password") is None
    assert users.authenticate("admin", "remembered-password") is not None
    with pytest.raises(SystemExit) as exc:
        main(["user", "set-password", "nobody", "--database-url", url])
    assert exc.value.code == 2 and "nobody" in capsys.readouterr().err


def test_secret_rotate_in_the_database_and_in_a_file(capsys, tmp_path, monkeypatch):
    from app.db.engine import make_engine, session_factory
    from app.services.users import UserService

    url = f"sqlite:///{tmp_path / 'keys.db'}"
    monkeypatch.delenv("PAMLAB_SECRET_KEY", raising=False)
    monkeypatch.delenv("PAMLAB_SECRET_KEY_FILE", raising=False)
    monkeypatch.setenv("PAMLAB_NEW_USER_PASSWORD", "some-password")
    run_cli(capsys, "user", "add", "ada", "--role", "admin", "--database-url", url)
    users = UserService(session_factory(make_engine(url)))
    before = users.secret(None)
    assert "database" in run_cli(capsys, "secret", "rotate", "--database-url", url)
    assert users.secret(None) != before and len(users.secret(None)) >= 32

    key_file = tmp_path / "keys" / "signing.key"
    run_cli(capsys, "secret", "rotate", "--key-file", str(key_file))
    first = users.secret(None, key_file)
    assert key_file.stat().st_mode & 0o777 == 0o600
    run_cli(capsys, "secret", "rotate", "--key-file", str(key_file))
    assert users.secret(None, key_file) != first
    monkeypatch.setenv("PAMLAB_SECRET_KEY", "x" * 40)
    with pytest.raises(SystemExit) as exc:
        main(["secret", "rotate", "--database-url", url])
    assert exc.value.code == 2


@pytest.mark.parametrize(
    ("env", "needle"),
    [
        ({}, "TLS"),
        ({"PAMLAB_BEHIND_PROXY": "1"}, "admin password"),
        ({"PAMLAB_ADMIN_PASSWORD": "a-long-password"}, "TLS"),
        # plain HTTP on the network for a proxy on this machine: anyone could go past the proxy
        ({"PAMLAB_BEHIND_PROXY": "1", "PAMLAB_ADMIN_PASSWORD": "a-long-password"}, "bind 127.0.0.1"),
    ],
)
def test_serve_refuses_an_exposed_address_without_password_and_tls(capsys, tmp_path, monkeypatch, env, needle):
    for name in (
        "PAMLAB_ADMIN_PASSWORD",
        "PAMLAB_BEHIND_PROXY",
        "PAMLAB_PROXY_ADDRESSES",
        "PAMLAB_SSL_CERTFILE",
        "PAMLAB_SSL_KEYFILE",
    ):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    url = f"sqlite:///{tmp_path / 'exposed.db'}"
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--host", "0.0.0.0", "--database-url", url])
    assert exc.value.code == 2 and needle in capsys.readouterr().err


def test_exposure_is_allowed_with_a_password_and_tls_or_a_proxy():
    from app.server import exposure_problems
    from app.settings import Settings

    assert exposure_problems(Settings(host="127.0.0.1"), users_exist=False) == []
    proxied = Settings(host="0.0.0.0", behind_proxy=True, proxy_addresses=["192.0.2.10"])  # on another machine
    assert exposure_problems(proxied, users_exist=True) == []
    tls = Settings(host="0.0.0.0", ssl_certfile="c.pem", ssl_keyfile="k.pem", admin_password="a-long-password")
    assert exposure_problems(tls, users_exist=False) == []
    assert len(exposure_problems(Settings(host="rig.example"), users_exist=False)) == 2
