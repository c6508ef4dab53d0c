"""`pamlab` command line: statics, simulate, reproduce, tune, bench, serve, user, secret, rig-emulator.

Bad arguments print a message naming the argument and exit with code 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn

from pydantic import ValidationError

from app.schemas.motion import (
    JOINT_MAX_DEG,
    JOINT_MIN_DEG,
    PAYLOAD_MAX_KG,
    LiftHoldReturnSpec,
    PayloadChangeSpec,
    StepPoint,
    StepsSpec,
    WaypointsSpec,
    payload_schedule,
)
from app.simulation import json_safe, run_simulation, write_csv
from pamcore.controllers.registry import CONTROLLERS
from pamcore.params import ParameterError
from pamcore.plant import DEFAULT_PRESET, PLANT_PRESETS


class UsageError(Exception):
    """Bad command-line input: reported with exit code 2."""


def _finite(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


def _gain(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=VALUE")
    return name.strip(), _finite(value)


def _pairs(text: str) -> list[tuple[float, float]]:
    out = []
    for item in text.split(","):
        t, sep, a = item.partition(":")
        if not sep:
            raise argparse.ArgumentTypeError(f"{item!r} is not TIME_S:ANGLE_DEG")
        out.append((_finite(t), _finite(a)))
    return out


def _payload_change(text: str) -> PayloadChangeSpec:
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"{text!r} is not TIME_S:PAYLOAD_KG[:RAMP_S]")
    values = [_finite(p) for p in parts]
    try:
        return PayloadChangeSpec(time_s=values[0], payload_kg=values[1], ramp_s=values[2] if len(values) == 3 else 2.0)
    except ValidationError as exc:
        raise argparse.ArgumentTypeError(_validation_text(exc)) from None


def _validation_text(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'value'}: {e['msg']}" for e in exc.errors())


def _print(payload: dict[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(json_safe(payload), indent=2, allow_nan=False))
        return
    for key, value in payload.items():
        if isinstance(value, dict):
            print(f"{key}:")
            for k2, v2 in value.items():
                print(f"  {k2}: {_fmt(v2)}")
        else:
            print(f"{key}: {_fmt(value)}")


def _fmt(value: Any) -> str:
    if isinstance(value, dict):
        return ", ".join(f"{k}={_fmt(v)}" for k, v in value.items())
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def cmd_statics(args: argparse.Namespace) -> None:
    from pamcore.plant import default_plant, nominal_model
    from pamcore.statics import holding_point

    if not JOINT_MIN_DEG <= args.angle_deg <= JOINT_MAX_DEG:
        raise UsageError(f"--angle-deg: {args.angle_deg} is outside the joint range {JOINT_MIN_DEG}-{JOINT_MAX_DEG}")
    if not 0 <= args.payload_kg <= PAYLOAD_MAX_KG:
        raise UsageError(f"--payload-kg: {args.payload_kg} is outside 0-{PAYLOAD_MAX_KG} kg")
    params = nominal_model() if args.params == "model" else default_plant()
    point = holding_point(params, math.radians(args.angle_deg), args.payload_kg)
    supply_kpa = params.valve.supply_gauge_pa / 1e3
    _print(
        {
            "params": args.params,
            "angle_deg": args.angle_deg,
            "payload_kg": args.payload_kg,
            "hold_pressure_kpa": point.hold_pressure_gauge_pa / 1e3,
            "holdable_at_supply": point.hold_pressure_gauge_pa / 1e3 <= supply_kpa,
            "torque_nm": point.torque_nm,
            "moment_arm_mm": point.moment_arm_m * 1e3,
            "tendon_angle_deg": math.degrees(point.tendon_angle_rad),
            "contraction_pct": point.contraction_ratio * 100,
            "contraction_mm": point.contraction_m * 1e3,
            "muscle_radius_mm": point.muscle_radius_m * 1e3,
            "max_payload_kg": point.max_payload_kg,
        },
        args.json,
    )


def _trajectory_spec(args: argparse.Namespace) -> LiftHoldReturnSpec | StepsSpec | WaypointsSpec:
    if args.trajectory == "lift-hold-return":
        return LiftHoldReturnSpec(
            rest_angle_deg=args.rest_angle_deg,
            hold_angle_deg=args.hold_angle_deg,
            rest_s=args.rest_s,
            lift_s=args.lift_s,
            hold_s=args.hold_s,
            return_s=args.return_s,
            final_rest_s=args.final_rest_s,
            shape=args.shape,
        )
    if args.trajectory == "steps":
        if not args.steps:
            raise UsageError("--steps: the steps trajectory needs --steps T:A,T:A,...")
        return StepsSpec(
            initial_angle_deg=args.rest_angle_deg,
            duration_s=args.duration_s,
            steps=[StepPoint(time_s=t, angle_deg=a) for t, a in args.steps],
        )
    if not args.waypoints:
        raise UsageError("--waypoints: the waypoints trajectory needs --waypoints T:A,T:A,...")
    return WaypointsSpec(points=[StepPoint(time_s=t, angle_deg=a) for t, a in args.waypoints], shape=args.shape)


def _plant_overrides(preset: str, plant_file: str | None) -> dict[str, Any]:
    """The checked overrides of --plant-file on the preset (app/plant_file.py); {} without one."""
    from app.plant_file import PlantFileError, load_plant_file

    if not plant_file:
        return {}
    try:
        return load_plant_file(preset, plant_file)[1]
    except PlantFileError as exc:
        raise UsageError(f"--plant-file: {exc.field}: {exc.reason}") from None
    except KeyError as exc:
        raise UsageError(f"--plant: {exc.args[0]}") from None


def cmd_simulate(args: argparse.Namespace) -> None:
    if not 0 <= args.payload_kg <= PAYLOAD_MAX_KG:
        raise UsageError(f"--payload-kg: {args.payload_kg} is outside 0-{PAYLOAD_MAX_KG} kg")
    try:
        spec = _trajectory_spec(args)
    except ValidationError as exc:
        raise UsageError(f"trajectory: {_validation_text(exc)}") from None
    overrides = _plant_overrides(args.plant, args.plant_file)
    try:
        schedule = payload_schedule(args.payload_kg, args.payload_change or [])
        outcome = run_simulation(
            args.controller, dict(args.gain or []), spec.to_pamcore(), schedule, args.seed, args.plant, overrides
        )
    except ParameterError as exc:
        raise UsageError(f"{exc.field}: {exc.reason}") from None
    if args.out:
        write_csv(outcome.result, Path(args.out))
    true = outcome.true_metrics
    report: dict[str, Any] = {
        "controller": args.controller,
        "plant": outcome.plant,
        **({"plant_file": str(args.plant_file)} if args.plant_file else {}),
        "payload_kg": args.payload_kg,
        "gains": outcome.gains,
        "scored_on": "measured angle",
        **outcome.metrics.as_dict(),
        "true_angle": {**true.overall.as_dict(), "start_delay_s": true.start_delay_s},
    }
    if args.out:
        report["csv"] = str(args.out)
    _print(report, args.json)


def cmd_reproduce(args: argparse.Namespace) -> None:
    from app.report.reproduce import write_report

    path = write_report(Path(args.out), quick=args.quick, sim_plant=args.sim_plant, rig_plant=args.rig_plant)
    print(f"report written to {path}")


def cmd_tune(args: argparse.Namespace) -> None:
    from app.tuning.cli import run_tune

    _print(run_tune(args, UsageError), args.json)


def cmd_bench(args: argparse.Namespace) -> None:
    from app.bench import run_benchmarks

    _print(run_benchmarks(batch_runs=args.batch_runs), args.json)


def cmd_serve(args: argparse.Namespace) -> None:
    from app.server import exposure_problems, is_loopback, serve
    from app.settings import Settings

    overrides = {
        k: v
        for k, v in {
            "host": args.host,
            "port": args.port,
            "database_url": args.database_url,
            "viser_port": args.viser_port,
            "driver": args.driver,
        }.items()
        if v is not None
    }
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        raise UsageError(_validation_text(exc)) from None
    try:
        settings.rate_hz()  # an unknown driver, or a rate above the driver's maximum (its capabilities)
    except ValueError as exc:
        raise UsageError(f"control_rate_hz: {exc}") from None
    if not is_loopback(settings.host):
        problems = exposure_problems(settings, users_exist=_user_service(settings.database_url).count() > 0)
        if problems:
            raise UsageError("; ".join(problems))
    serve(settings)


def _user_service(database_url: str | None) -> Any:
    from app.db.engine import make_engine, migrate, session_factory
    from app.services.users import UserService
    from app.settings import Settings

    url = database_url or Settings().database_url
    migrate(url)
    return UserService(session_factory(make_engine(url)))


def _new_password(args: argparse.Namespace) -> str:
    import getpass
    import os

    if args.password_stdin:
        password = sys.stdin.readline()
    else:
        password = os.environ.get("PAMLAB_NEW_USER_PASSWORD") or getpass.getpass(f"password for {args.name}: ")
    password = password.strip()
    if len(password) < 8:
        raise UsageError("password: needs at least 8 characters")
    return password


def cmd_user_add(args: argparse.Namespace) -> None:
    from app.services.errors import Conflict

    password = _new_password(args)
    try:
        _user_service(args.database_url).add(args.name, password, args.role)
    except Conflict as exc:
        raise UsageError(str(exc)) from None
    print(f"user {args.name} added with role {args.role}")


def cmd_rig_emulator(args: argparse.Namespace) -> None:
    from app.rig.device import PayloadStep
    from app.rig.emulator import PLANTS, EmulatorConfig, ListenError, derive_http_port, run_emulator

    checks = [
        ("--port", 0 <= args.port <= 65535, f"{args.port} is not a TCP port (0: any free one)"),
        ("--http-port", args.http_port is None or 0 <= args.http_port <= 65535, f"{args.http_port} is not a TCP port"),
        ("--unit", 1 <= args.unit <= 247, f"{args.unit} is not a Modbus unit id 1-247"),
        ("--plant", args.plant in PLANTS, f"{args.plant!r} is not available here; this build has {sorted(PLANTS)}"),
        ("--payload-kg", 0 <= args.payload_kg <= PAYLOAD_MAX_KG, f"{args.payload_kg} is outside 0-{PAYLOAD_MAX_KG} kg"),
        ("--rate-hz", 100 <= args.rate_hz <= 10_000, f"{args.rate_hz} is outside 100-10000 Hz"),
        ("--watchdog-ms", 1 <= args.watchdog_ms <= 10_000, f"{args.watchdog_ms} is outside 1-10000 ms"),
        ("--latency-ms", args.latency_ms >= 0, "must not be negative"),
        ("--jitter-ms", args.jitter_ms >= 0, "must not be negative"),
        ("--drop-probability", 0 <= args.drop_probability <= 1, "must be 0-1"),
    ]
    for flag, ok, why in checks:
        if not ok:
            raise UsageError(f"{flag}: {why}")
    overrides = _plant_overrides(args.plant, args.plant_file)
    try:
        http_port = derive_http_port(args.port, args.http_port)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    config = EmulatorConfig(
        host=args.host,
        port=args.port,
        http_port=None if args.no_http else http_port,
        unit=args.unit,
        plant=args.plant,
        plant_overrides=overrides,
        payload_kg=args.payload_kg,
        payload_changes=[PayloadStep(c.time_s, c.payload_kg, c.ramp_s) for c in args.payload_change or []],
        rest_angle_deg=args.rest_angle_deg,
        rate_hz=args.rate_hz,
        watchdog_ms=args.watchdog_ms,
        seed=args.seed,
        latency_ms=args.latency_ms,
        jitter_ms=args.jitter_ms,
        drop_probability=args.drop_probability,
    )
    try:
        run_emulator(config)
    except ListenError as exc:
        raise UsageError(str(exc)) from None


def cmd_identify(args: argparse.Namespace) -> None:
    from app.identify_cli import run_identify

    _print(run_identify(args, UsageError), args.json)


def cmd_user_set_password(args: argparse.Namespace) -> None:
    """Also the way back in when the admin password is lost: run where the database is."""
    from app.services.errors import NotFound

    password = _new_password(args)
    try:
        _user_service(args.database_url).update(args.name, by="cli", password=password)
    except NotFound:
        raise UsageError(f"no user {args.name!r}") from None
    print(f"password of {args.name} changed")


def cmd_secret_rotate(args: argparse.Namespace) -> None:
    from app.services.users import write_secret_file
    from app.settings import Settings

    settings = Settings()
    if settings.secret_key:
        raise UsageError("PAMLAB_SECRET_KEY is set: the key is yours to change there")
    key_file = Path(args.key_file) if args.key_file else settings.secret_key_file
    if key_file is not None:
        write_secret_file(key_file)
        print(f"new signing key written to {key_file}; restart the service: every token signed before is refused")
        return
    _user_service(args.database_url).rotate_secret()
    print("new signing key in the database; restart the service: every token signed before is refused")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pamlab", description="PAM heavy-lift arm: control, simulation, tuning")
    sub = parser.add_subparsers(dest="command", required=True)

    st = sub.add_parser("statics", help="pressure and torque to hold a payload at an angle")
    st.add_argument("--payload-kg", type=_finite, required=True)
    st.add_argument("--angle-deg", type=_finite, required=True)
    st.add_argument(
        "--params",
        choices=("model", "plant"),
        default="model",
        help="the tabulated parameter set (model) or the mismatched simulated plant",
    )
    st.add_argument("--json", action="store_true")
    st.set_defaults(handler=cmd_statics)

    si = sub.add_parser("simulate", help="one closed-loop run at 1 kHz; prints its metrics")
    si.add_argument("--controller", choices=sorted(CONTROLLERS), required=True)
    si.add_argument("--payload-kg", type=_finite, required=True)
    si.add_argument("--gain", type=_gain, action="append", metavar="NAME=VALUE")
    si.add_argument("--trajectory", choices=("lift-hold-return", "steps", "waypoints"), default="lift-hold-return")
    si.add_argument("--rest-angle-deg", type=_finite, default=10.0, help="rest angle, or the initial angle of steps")
    si.add_argument("--hold-angle-deg", type=_finite, default=80.0)
    for name in ("rest", "lift", "hold", "return", "final-rest"):
        si.add_argument(f"--{name}-s", type=_finite, default=5.0, help=f"{name} segment duration")
    si.add_argument("--shape", choices=("linear", "smooth"), default="linear")
    si.add_argument("--steps", type=_pairs, help="T:A,T:A,... step times [s] and angles [deg]")
    si.add_argument("--waypoints", type=_pairs, help="T:A,T:A,... waypoint times [s] and angles [deg]")
    si.add_argument("--duration-s", type=_finite, default=20.0, help="length of a steps run")
    si.add_argument("--payload-change", type=_payload_change, action="append", metavar="T:M:RAMP_S")
    si.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    si.add_argument(
        "--plant",
        choices=sorted(PLANT_PRESETS),
        default=DEFAULT_PRESET,
        help="the simulated plant: the paper's simulation (paper-sim) or one with the rig's low-pressure deficit",
    )
    si.add_argument("--plant-file", help="JSON object of PlantParams overrides on --plant (docs/identification.md)")
    si.add_argument("--out", help="write every signal at 1 kHz to this CSV file")
    si.add_argument("--json", action="store_true")
    si.set_defaults(handler=cmd_simulate)

    rp = sub.add_parser("reproduce", help="rerun the paper's study and write a report")
    rp.add_argument("--out", required=True, help="folder for report.md, figures and figures.json")
    rp.add_argument("--quick", action="store_true", help="coarser sweeps (for tests)")
    rp.add_argument(
        "--sim-plant",
        choices=sorted(PLANT_PRESETS),
        default="paper-sim",
        help="plant of the paper's simulation figures (5-7)",
    )
    rp.add_argument(
        "--rig-plant",
        choices=sorted(PLANT_PRESETS),
        default="rig-like",
        help="plant standing in for the rig in the experimental figures (8-16)",
    )
    rp.set_defaults(handler=cmd_reproduce)

    sv = sub.add_parser("serve", help="the service: web process, control process, database")
    sv.add_argument("--host")
    sv.add_argument("--port", type=int)
    sv.add_argument("--database-url", help="any SQLAlchemy URL (default sqlite:///pamlab.db)")
    sv.add_argument("--viser-port", type=int)
    sv.add_argument("--driver", choices=("sim", "modbus"))
    sv.set_defaults(handler=cmd_serve)

    us = sub.add_parser("user", help="manage users")
    us_sub = us.add_subparsers(dest="user_command", required=True)
    ua = us_sub.add_parser("add", help="add a user (password from the prompt, stdin or PAMLAB_NEW_USER_PASSWORD)")
    ua.add_argument("name")
    ua.add_argument("--role", choices=("viewer", "operator", "admin"), required=True)
    ua.add_argument("--database-url")
    ua.add_argument("--password-stdin", action="store_true")
    ua.set_defaults(handler=cmd_user_add)
    up = us_sub.add_parser(
        "set-password",
        help="set a user's password (password from the prompt, stdin or PAMLAB_NEW_USER_PASSWORD); "
        "run where the database is, also when the admin password is lost",
    )
    up.add_argument("name")
    up.add_argument("--database-url")
    up.add_argument("--password-stdin", action="store_true")
    up.set_defaults(handler=cmd_user_set_password)

    se = sub.add_parser("secret", help="the token-signing key")
    se_sub = se.add_subparsers(dest="secret_command", required=True)
    sr = se_sub.add_parser("rotate", help="a new signing key (in PAMLAB_SECRET_KEY_FILE, or the database)")
    sr.add_argument("--database-url")
    sr.add_argument("--key-file", help="write the key here (default PAMLAB_SECRET_KEY_FILE)")
    sr.set_defaults(handler=cmd_secret_rotate)

    tu = sub.add_parser("tune", help="a tuning job by simulation: grid sweep, Optuna optimisation, robust study")
    from app.tuning.cli import add_arguments

    add_arguments(tu)
    tu.set_defaults(handler=cmd_tune)

    bn = sub.add_parser("bench", help="simulation speed, side by side with solve_ivp")
    bn.add_argument("--batch-runs", type=int, default=400)
    bn.add_argument("--json", action="store_true")
    bn.set_defaults(handler=cmd_bench)

    from app.identify_cli import add_parser as add_identify_parser

    add_identify_parser(sub, cmd_identify)

    em = sub.add_parser("rig-emulator", help="the emulated rig as a Modbus TCP device (docs/modbus.md)")
    em.add_argument("--host", default="127.0.0.1", help="Modbus listen address")
    em.add_argument("--port", type=int, default=5020, help="Modbus TCP port (0: any free one, printed)")
    em.add_argument("--http-port", type=int, help="loopback HTTP endpoint for payload and faults (--port + 1)")
    em.add_argument("--no-http", action="store_true")
    em.add_argument("--unit", type=int, default=1, help="Modbus unit id the device answers to")
    em.add_argument("--plant", default="paper-sim", help="pamcore plant preset")
    em.add_argument("--plant-file", help="JSON object of PlantParams overrides on --plant (docs/identification.md)")
    em.add_argument("--payload-kg", type=_finite, default=0.0)
    em.add_argument("--payload-change", type=_payload_change, action="append", metavar="T:M:RAMP_S")
    em.add_argument("--rest-angle-deg", type=_finite, default=10.0, help="where the arm rests at power-up")
    em.add_argument("--rate-hz", type=_finite, default=2000.0, help="device sample and plant step rate")
    em.add_argument("--watchdog-ms", type=_finite, default=50.0)
    em.add_argument("--seed", type=int, default=0, help="sensor-noise and link-fault seed")
    em.add_argument("--latency-ms", type=_finite, default=0.0, help="added to every reply")
    em.add_argument("--jitter-ms", type=_finite, default=0.0, help="uniform extra latency 0..J")
    em.add_argument("--drop-probability", type=_finite, default=0.0, help="fraction of replies never sent")
    em.set_defaults(handler=cmd_rig_emulator)
    return parser


def _fail(message: str) -> NoReturn:
    print(f"pamlab: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def main(argv: Sequence[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.handler(args)
    except UsageError as exc:
        _fail(str(exc))


if __name__ == "__main__":
    main()
