"""`pamlab identify`: fit a plant model to recorded runs (pamcore/identify/, docs/identification.md).

The runs come from the service's database (--db URL: each run's stored samples, app/services/recorder.py)
or from a JSON file (--runs-file F: {"runs": [{"id", "t_s", "u_v", "theta_measured_deg",
"pressure_measured_kpa", "payload_kg"}]}, the columns of `pamlab simulate --out`). The result is printed;
--out writes the model as a plant file (overrides on --base) for --plant-file and PAMLAB_SIM_PLANT_FILE.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pamcore.params import ParameterError
from pamcore.plant import PLANT_PRESETS, plant_preset

if TYPE_CHECKING:  # scipy is imported when a fit runs, not whenever the command line is parsed
    from pamcore.identify import RecordedRun

RUN_FILE_KEYS = ("t_s", "u_v", "theta_measured_deg", "pressure_measured_kpa", "payload_kg")
MAX_RUNS_FILE_BYTES = 512 << 20


def run_ids(text: str) -> list[int]:
    try:
        ids = [int(item) for item in text.split(",") if item.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of run ids") from None
    if not ids:
        raise argparse.ArgumentTypeError("name at least one run id")
    return ids


def _names(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def add_run_source(parser: argparse.ArgumentParser) -> None:
    """--runs-file or --db: where a command reads recorded runs from (file_runs, db_runs)."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--runs-file", help="JSON file of recorded runs (columns as `pamlab simulate --out`)")
    source.add_argument("--db", help="the service's database URL (any SQLAlchemy URL)")


def add_parser(sub: Any, handler: Callable[[argparse.Namespace], None]) -> None:
    p = sub.add_parser(
        "identify", help="fit plant parameters to recorded runs (open-loop replay, bounded least squares)"
    )
    add_run_source(p)
    p.add_argument("--runs", type=run_ids, required=True, help="ids of the runs to fit: 1,2,3")
    p.add_argument("--holdout", type=run_ids, required=True, help="ids of the runs to score the model on: 4")
    p.add_argument("--base", choices=sorted(PLANT_PRESETS), default="paper-sim", help="preset the model starts from")
    p.add_argument(
        "--parameters",
        type=_names,
        help="comma-separated names (default: the nine of docs/identification.md)",
    )
    p.add_argument("--starts", type=int, default=3, help="multi-start: the base and starts - 1 points around it")
    p.add_argument("--seed", type=int, default=0, help="seed of the extra starts")
    p.add_argument("--out", help="write the model as a plant file (overrides on --base) here")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=handler)


def file_runs(path: Path, wanted: Sequence[int]) -> dict[int, RecordedRun]:
    from pamcore.identify import RecordedRun

    try:
        if path.stat().st_size > MAX_RUNS_FILE_BYTES:
            raise ParameterError("--runs-file", f"{path} is larger than {MAX_RUNS_FILE_BYTES} bytes")
        data = json.loads(path.read_text(encoding="utf-8"), parse_constant=_refuse)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ParameterError("--runs-file", f"cannot read {path}: {exc}") from None
    runs = data.get("runs") if isinstance(data, dict) else None
    if not isinstance(runs, list):
        raise ParameterError("--runs-file", 'must be a JSON object {"runs": [...]}')
    by_id: dict[int, dict[str, Any]] = {}
    for k, run in enumerate(runs):
        if not isinstance(run, dict) or isinstance(run.get("id"), bool) or not isinstance(run.get("id"), int):
            raise ParameterError(f"--runs-file: runs[{k}].id", "each run needs a whole-number id")
        by_id[run["id"]] = run
    out = {}
    for run_id in wanted:
        if run_id not in by_id:
            raise ParameterError("--runs", f"no run {run_id} in {path}")
        run = by_id[run_id]
        columns = {}
        for key in RUN_FILE_KEYS:
            value = run.get(key)
            if not isinstance(value, list) or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in value
            ):
                raise ParameterError(f"--runs-file: run {run_id}.{key}", "must be a list of numbers")
            columns[key] = np.asarray(value, dtype=float)
        out[run_id] = RecordedRun(
            t=columns["t_s"],
            u=columns["u_v"],
            theta=np.radians(columns["theta_measured_deg"]),
            pressure=columns["pressure_measured_kpa"] * 1e3,
            payload_kg=columns["payload_kg"],
            name=f"run {run_id}",
        )
    return out


def _refuse(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def recorded_run(run_id: int, samples: np.ndarray, start_tick: int | None) -> RecordedRun:
    """A stored run's samples (app/services/recorder.py RECORDED columns) as identification data: from its
    start tick, on consecutive ticks, the measured angle and pressure and the command sent at each."""
    from app.services.recorder import RECORDED
    from pamcore.identify import RecordedRun

    col = {name: i for i, name in enumerate(RECORDED)}
    if start_tick is not None:
        samples = samples[samples[:, col["tick"]] >= start_tick]
    if len(samples) == 0:
        raise ParameterError("--runs", f"run {run_id} has no recorded samples")
    ticks = samples[:, col["tick"]]
    if np.any(np.diff(ticks) != 1.0):
        raise ParameterError("--runs", f"run {run_id} misses samples (its ticks are not consecutive)")
    clock = samples[:, col["t"]]
    dt = float(np.median(np.diff(clock))) if len(clock) > 1 else math.nan
    if not math.isfinite(dt) or dt <= 0.0:
        raise ParameterError("--runs", f"run {run_id} has no control period in its samples")
    # the plant steps once per tick: time is the tick count at the nominal period, not the jittered clock
    nominal = 1.0 / round(1.0 / dt)
    return RecordedRun(
        t=(ticks - ticks[0]) * nominal,
        u=samples[:, col["u"]],
        theta=samples[:, col["theta"]],
        pressure=samples[:, col["pressure"]],
        payload_kg=samples[:, col["payload_kg"]],
        name=f"run {run_id}",
    )


def db_runs(url: str, wanted: Sequence[int]) -> dict[int, RecordedRun]:
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError, SQLAlchemyError

    from app.db import models as m
    from app.db.engine import make_engine, session_factory
    from app.services.recorder import load_samples

    try:
        parsed = make_url(url)
    except ArgumentError as exc:
        raise ParameterError("--db", f"not a database URL: {exc}") from None
    # SQLite would create an empty database at a mistyped path: refuse the path instead
    file = parsed.database if parsed.get_backend_name() == "sqlite" else None
    if file not in (None, "", ":memory:") and not Path(str(file)).is_file():
        raise ParameterError("--db", f"no database file {parsed.database}")
    engine = make_engine(url)
    try:
        with session_factory(engine)() as session:
            out = {}
            for run_id in wanted:
                run = session.get(m.Run, run_id)
                if run is None:
                    raise ParameterError("--runs", f"no run {run_id} in the database")
                out[run_id] = recorded_run(run_id, load_samples(session, run_id), run.start_tick)
            return out
    except SQLAlchemyError as exc:
        raise ParameterError("--db", f"cannot read runs there (a pamlab database?): {exc.__class__.__name__}") from None
    finally:
        engine.dispose()


def run_identify(args: argparse.Namespace, usage_error: type[Exception]) -> dict[str, Any]:
    from pamcore.identify import identify

    overlap = sorted(set(args.runs) & set(args.holdout))
    if overlap:
        raise usage_error(f"--holdout: run {overlap[0]} is also in --runs: a held-out run must not be fitted")
    if not 1 <= args.starts <= 50:
        raise usage_error(f"--starts: {args.starts} is outside 1-50")
    try:
        wanted = [*args.runs, *args.holdout]
        runs = file_runs(Path(args.runs_file), wanted) if args.runs_file else db_runs(args.db, wanted)
        result = identify(
            [runs[i] for i in args.runs],
            [runs[i] for i in args.holdout],
            plant_preset(args.base),
            args.parameters,
            starts=args.starts,
            seed=args.seed,
        )
    except ParameterError as exc:
        # a flag's name where the error is about one, else the run's field ("run 3.t: ...")
        field = f"--{exc.field}" if exc.field in ("parameters", "starts") else exc.field
        raise usage_error(f"{field}: {exc.reason}") from None
    if args.out:
        Path(args.out).write_text(json.dumps(result.overrides, indent=2, allow_nan=False) + "\n")
    report = {"base": args.base, "runs": args.runs, "holdout": args.holdout, **result.as_dict()}
    if args.out:
        report["plant_file"] = str(args.out)
    return report
