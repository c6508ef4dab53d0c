"""`pamlab tune`: one tuning job from the command line, stored in pamlab's database like the service's.

    pamlab tune --controller fuzzy --gain g1=0.15:1.05:21 --gain h=0.2:2.0:21 --fixed g2=0.6 --payloads 23
    pamlab tune --kind optuna --controller pid --gain k_p=0.5:3 --gain k_i=0.5:5 --payloads 11,23,45 --trials 60
    pamlab tune --kind robust --controller fuzzy --gain g1=0.3:0.7:5 --gain h=0.4:1.2:5 --payloads 11,23,34,45 \\
        --draws 100

Kept out of app/cli.py so that building the parser imports nothing heavy.
"""

from __future__ import annotations

import argparse
import json
import math
from typing import Any


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


def _axis(text: str) -> dict[str, Any]:
    name, sep, rest = text.partition("=")
    parts = rest.split(":")
    if not sep or not name or len(parts) not in (2, 3, 4):
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=LOW:HIGH[:POINTS[:log]]")
    axis: dict[str, Any] = {"name": name.strip(), "low": _number(parts[0]), "high": _number(parts[1])}
    if len(parts) >= 3:
        try:
            axis["points"] = int(parts[2])
        except ValueError:
            raise argparse.ArgumentTypeError(f"{parts[2]!r} is not a whole number of points") from None
    if len(parts) == 4:
        if parts[3] != "log":
            raise argparse.ArgumentTypeError(f"{parts[3]!r}: the fourth field can only be 'log'")
        axis["log"] = True
    return axis


def _fixed(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=VALUE")
    return name.strip(), _number(value)


def _payloads(text: str) -> list[float]:
    return [_number(p) for p in text.split(",") if p.strip()]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--kind", choices=("grid", "optuna", "robust"), default="grid")
    p.add_argument("--controller", choices=("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy"), required=True)
    p.add_argument("--gain", type=_axis, action="append", required=True, metavar="NAME=LOW:HIGH[:POINTS[:log]]")
    p.add_argument("--fixed", type=_fixed, action="append", metavar="NAME=VALUE", help="a gain held fixed")
    p.add_argument("--payloads", type=_payloads, default=[23.0], metavar="KG[,KG...]")
    p.add_argument("--plant", choices=("paper-sim", "rig-like"), default="paper-sim")
    p.add_argument("--trajectory-json", help="a trajectory spec as the API takes it (default lift-hold-return)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--w-nu", type=_number, default=0.25)
    p.add_argument("--w-omega", type=_number, default=0.75)
    p.add_argument("--objective", choices=("j", "nu_omega"), default="j", help="optuna: J, or nu and omega")
    p.add_argument("--trials", type=int, default=60, help="optuna trials")
    p.add_argument("--trials-per-batch", type=int, default=16)
    p.add_argument("--draws", type=int, default=20, help="robust: plant draws per candidate and payload")
    p.add_argument(
        "--dask",
        action="store_true",
        help="run on Dask: PAMLAB_DASK_SCHEDULER, or a local cluster of PAMLAB_DASK_WORKERS processes",
    )
    p.add_argument("--database-url", help="where the job and its points are stored (default PAMLAB_DATABASE_URL)")
    p.add_argument("--points", action="store_true", help="print every evaluated point too")
    p.add_argument("--json", action="store_true")


def spec_from_args(args: argparse.Namespace) -> dict[str, Any]:
    spec: dict[str, Any] = {
        "kind": args.kind,
        "controller": args.controller,
        "gains": args.gain,
        "fixed_gains": dict(args.fixed or []),
        "payloads_kg": args.payloads,
        "plant": args.plant,
        "seed": args.seed,
        "w_nu": args.w_nu,
        "w_omega": args.w_omega,
        "objective": args.objective,
        "trials": args.trials,
        "trials_per_batch": args.trials_per_batch,
        "draws": args.draws,
    }
    if args.trajectory_json:
        try:
            spec["trajectory"] = json.loads(args.trajectory_json)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--trajectory-json: {exc}") from None
    return spec


def run_tune(args: argparse.Namespace, usage_error: type[Exception]) -> dict[str, Any]:
    from pydantic import ValidationError

    from app.db.engine import make_engine, migrate, session_factory
    from app.schemas.tuning import JobOut, TuningSpec
    from app.services.errors import Invalid
    from app.settings import Settings
    from app.tuning.runner import execute, submit
    from app.tuning.store import TuningStore
    from app.tuning.work import DaskExecutor, Executor, LocalExecutor

    try:
        spec = TuningSpec.model_validate(spec_from_args(args))
    except (ValidationError, ValueError) as exc:
        raise usage_error(_validation_text(exc)) from None
    url = args.database_url or Settings().database_url
    migrate(url)
    engine = make_engine(url)
    store = TuningStore(session_factory(engine))
    try:
        job_id, checked = submit(store, "cli", spec)
    except Invalid as exc:
        raise usage_error(f"{exc.field}: {exc.reason}") from None
    cluster = client = None
    try:
        executor: Executor = LocalExecutor()
        if args.dask:
            from app.tuning.cluster import ClusterConfig, connect

            client, cluster = connect(ClusterConfig.from_env())
            executor = DaskExecutor(client)
        execute(store, job_id, checked, executor, url)
        return JobOut(**store.get(job_id, with_points=args.points)).model_dump(mode="json")
    finally:
        if client is not None:
            from app.tuning.cluster import close

            close(client, cluster)
        engine.dispose()


def _validation_text(exc: Exception) -> str:
    from pydantic import ValidationError

    if isinstance(exc, ValidationError):
        return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'value'}: {e['msg']}" for e in exc.errors())
    return str(exc)
