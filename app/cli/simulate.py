"""`pamlab statics`, `simulate`, `reproduce`, `tune`, `bench`, `identify`, `payload-holds`: the model and
simulation commands."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from app.cli.args import (
    UsageError,
    finite,
    gain,
    pairs,
    payload_change,
    plant_overrides,
    print_result,
    validation_text,
)
from app.schemas.motion import (
    JOINT_MAX_DEG,
    JOINT_MIN_DEG,
    PAYLOAD_MAX_KG,
    LiftHoldReturnSpec,
    StepPoint,
    StepsSpec,
    WaypointsSpec,
    payload_schedule,
)
from app.simulation import run_simulation, write_csv
from pamcore.controllers.registry import CONTROLLERS
from pamcore.params import ParameterError
from pamcore.plant import DEFAULT_PRESET, PLANT_PRESETS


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
    print_result(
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


def model_ref(text: str) -> tuple[str, int | None]:
    """NAME or NAME:VERSION of --model."""
    name, sep, version = text.partition(":")
    if not name.strip():
        raise argparse.ArgumentTypeError(f"{text!r}: name the model (NAME or NAME:VERSION)")
    if not sep:
        return name, None
    if not version.isdigit() or int(version) < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: the version is a whole number from 1")
    return name, int(version)


def _stored_model(ref: tuple[str, int | None], database_url: str | None) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """(base preset, overrides, what it is) of a stored model (app/services/models.py::stored_plant)."""
    from app.db.engine import make_engine, migrate, session_factory
    from app.services.errors import Invalid
    from app.services.models import stored_plant
    from app.settings import Settings

    url = database_url or Settings().database_url
    migrate(url)
    engine = make_engine(url)
    try:
        _, what = stored_plant(session_factory(engine), ref[0], ref[1])
    except Invalid as exc:
        raise UsageError(f"--model: {exc.reason}") from None
    finally:
        engine.dispose()
    return str(what["base"]), dict(what["overrides"]), what


def cmd_simulate(args: argparse.Namespace) -> None:
    if not 0 <= args.payload_kg <= PAYLOAD_MAX_KG:
        raise UsageError(f"--payload-kg: {args.payload_kg} is outside 0-{PAYLOAD_MAX_KG} kg")
    try:
        spec = _trajectory_spec(args)
    except ValidationError as exc:
        raise UsageError(f"trajectory: {validation_text(exc)}") from None
    preset, model = args.plant, None
    if args.model is not None:
        if args.plant_file:
            raise UsageError("--model: a stored model is its own plant; give it or --plant-file, not both")
        preset, overrides, model = _stored_model(args.model, args.database_url)
    else:
        overrides = plant_overrides(args.plant, args.plant_file)
    try:
        schedule = payload_schedule(args.payload_kg, args.payload_change or [])
        outcome = run_simulation(
            args.controller, dict(args.gain or []), spec.to_pamcore(), schedule, args.seed, preset, overrides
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
        **({"model": model} if model else {}),
        "payload_kg": args.payload_kg,
        "gains": outcome.gains,
        "scored_on": "measured angle",
        **outcome.metrics.as_dict(),
        "true_angle": {**true.overall.as_dict(), "start_delay_s": true.start_delay_s},
    }
    if args.out:
        report["csv"] = str(args.out)
    print_result(report, args.json)


def cmd_reproduce(args: argparse.Namespace) -> None:
    from app.report.reproduce import write_report

    path = write_report(Path(args.out), quick=args.quick, sim_plant=args.sim_plant, rig_plant=args.rig_plant)
    print(f"report written to {path}")


def cmd_tune(args: argparse.Namespace) -> None:
    from app.tuning.cli import run_tune

    print_result(run_tune(args, UsageError), args.json)


def cmd_bench(args: argparse.Namespace) -> None:
    from app.bench import run_benchmarks

    print_result(run_benchmarks(batch_runs=args.batch_runs), args.json)


def cmd_identify(args: argparse.Namespace) -> None:
    from app.identify_cli import run_identify

    print_result(run_identify(args, UsageError), args.json)


def cmd_payload_holds(args: argparse.Namespace) -> None:
    from app.holds_cli import run_payload_holds

    print_result(run_payload_holds(args, UsageError), args.json)


def add_parsers(sub: Any) -> None:
    st = sub.add_parser("statics", help="pressure and torque to hold a payload at an angle")
    st.add_argument("--payload-kg", type=finite, required=True)
    st.add_argument("--angle-deg", type=finite, required=True)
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
    si.add_argument("--payload-kg", type=finite, required=True)
    si.add_argument("--gain", type=gain, action="append", metavar="NAME=VALUE")
    si.add_argument("--trajectory", choices=("lift-hold-return", "steps", "waypoints"), default="lift-hold-return")
    si.add_argument("--rest-angle-deg", type=finite, default=10.0, help="rest angle, or the initial angle of steps")
    si.add_argument("--hold-angle-deg", type=finite, default=80.0)
    for name in ("rest", "lift", "hold", "return", "final-rest"):
        si.add_argument(f"--{name}-s", type=finite, default=5.0, help=f"{name} segment duration")
    si.add_argument("--shape", choices=("linear", "smooth"), default="linear")
    si.add_argument("--steps", type=pairs, help="T:A,T:A,... step times [s] and angles [deg]")
    si.add_argument("--waypoints", type=pairs, help="T:A,T:A,... waypoint times [s] and angles [deg]")
    si.add_argument("--duration-s", type=finite, default=20.0, help="length of a steps run")
    si.add_argument("--payload-change", type=payload_change, action="append", metavar="T:M:RAMP_S")
    si.add_argument("--seed", type=int, default=0, help="sensor-noise seed")
    si.add_argument(
        "--plant",
        choices=sorted(PLANT_PRESETS),
        default=DEFAULT_PRESET,
        help="the simulated plant: the paper's simulation (paper-sim) or one with the rig's low-pressure deficit",
    )
    si.add_argument("--plant-file", help="JSON object of PlantParams overrides on --plant (docs/identification.md)")
    si.add_argument(
        "--model",
        type=model_ref,
        metavar="NAME[:VERSION]",
        help="a stored plant model from the database (its newest fitted version unless VERSION); replaces --plant",
    )
    si.add_argument("--database-url", help="where --model is stored (default PAMLAB_DATABASE_URL)")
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

    from app.holds_cli import add_parser as add_holds_parser

    add_holds_parser(sub, cmd_payload_holds)
