"""`pamlab tune`: one tuning job from the command line, stored in pamlab's database like the service's.

    pamlab tune --controller fuzzy --gain g1=0.15:1.05:21 --gain h=0.2:2.0:21 --fixed g2=0.6 --payloads 23
    pamlab tune --kind optuna --controller pid --gain k_p=0.5:3 --gain k_i=0.5:5 --payloads 11,23,45 --trials 60
    pamlab tune --kind robust --controller fuzzy --gain g1=0.3:0.7:5 --gain h=0.4:1.2:5 --payloads 11,23,34,45 \\
        --draws 100

Kept out of app/cli.py so that building the parser imports nothing heavy.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import IO, Any

from app.arg_types import finite

# pamcore.controllers.CONTROLLERS, written out so that the parser imports no kernel (a test keeps them equal)
CONTROLLER_CHOICES = ("pid", "fuzzy", "ff", "ff+pid", "ff+fuzzy", "cascade")


def _axis(text: str) -> dict[str, Any]:
    name, sep, rest = text.partition("=")
    parts = rest.split(":")
    if not sep or not name or len(parts) not in (2, 3, 4):
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=LOW:HIGH[:POINTS[:log]]")
    axis: dict[str, Any] = {"name": name.strip(), "low": finite(parts[0]), "high": finite(parts[1])}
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
    return name.strip(), finite(value)


def _payloads(text: str) -> list[float]:
    return [finite(p) for p in text.split(",") if p.strip()]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--kind", choices=("grid", "optuna", "robust"), default="grid")
    p.add_argument("--controller", choices=CONTROLLER_CHOICES, required=True)
    p.add_argument("--gain", type=_axis, action="append", required=True, metavar="NAME=LOW:HIGH[:POINTS[:log]]")
    p.add_argument("--fixed", type=_fixed, action="append", metavar="NAME=VALUE", help="a gain held fixed")
    p.add_argument("--payloads", type=_payloads, default=[23.0], metavar="KG[,KG...]")
    p.add_argument("--plant", choices=("paper-sim", "rig-like"), default="paper-sim")
    p.add_argument("--trajectory-json", help="a trajectory spec as the API takes it (default lift-hold-return)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--w-nu", type=finite, default=0.25)
    p.add_argument("--w-omega", type=finite, default=0.75)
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
    p.add_argument("--csv", metavar="PATH", help="write every evaluated point to this CSV file")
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
    if args.csv:  # checked before the job, so that a bad path costs no run and stores nothing
        target = Path(args.csv)
        folder = target.parent if str(target.parent) else Path(".")
        if target.is_dir() or not folder.is_dir() or not os.access(folder, os.W_OK):
            raise usage_error(f"--csv: cannot write a file at {args.csv}")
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
        printer = ProgressPrinter(sys.stderr, job_id)
        execute(store, job_id, checked, executor, url, on_progress=printer)
        printer.end()
        job = JobOut(**store.get(job_id, with_points=args.points or bool(args.csv))).model_dump(mode="json")
        if args.csv:
            with open(args.csv, "w", newline="") as f:
                write_points_csv(job["points"] or [], f)
            job["csv"] = args.csv
            if not args.points:
                job.pop("points")
        return job
    finally:
        if client is not None:
            from app.tuning.cluster import close

            close(client, cluster)
        engine.dispose()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    return f"{h}:{rest // 60:02d}:{rest % 60:02d}" if h else f"{rest // 60}:{rest % 60:02d}"


class ProgressPrinter:
    """A job's progress on a stream (stderr): a bar redrawn in place where the stream is a terminal, else
    a line now and then, so a log or a pipe gets a readable record, not a stream of carriage returns."""

    BAR = 28
    TERMINAL_PERIOD_S = 0.1
    LINE_PERIOD_S = 2.0

    def __init__(self, stream: IO[str], job_id: int, clock: Any = time.monotonic) -> None:
        self.stream = stream
        self.job_id = job_id
        self.clock = clock
        self.terminal = bool(getattr(stream, "isatty", lambda: False)())
        self._last = -math.inf
        self._drawn = False
        self._text = ""

    def __call__(self, _job_id: int, progress: Any) -> None:
        now = self.clock()
        finished = progress.done >= progress.total
        period = self.TERMINAL_PERIOD_S if self.terminal else self.LINE_PERIOD_S
        if not finished and now - self._last < period:
            return
        self._last = now
        self._text = self.line(progress.done, progress.total, progress.rate, progress.eta_s)
        if self.terminal:
            self.stream.write("\r" + self._text + "\x1b[K")
            self._drawn = True
        else:
            self.stream.write(self._text + "\n")
        self.stream.flush()

    def line(self, done: int, total: int, rate: float | None, eta_s: float | None) -> str:
        fraction = done / total if total else 1.0
        speed = f"{rate:.1f} runs/s" if rate else "- runs/s"
        left = f"{_duration(eta_s)} left" if eta_s is not None else "time left unknown"
        text = f"job {self.job_id}: {done}/{total} runs ({100 * fraction:.0f} %), {speed}, {left}"
        if self.terminal:
            filled = int(round(self.BAR * fraction))
            text = f"[{'#' * filled}{'.' * (self.BAR - filled)}] " + text
        return text

    def end(self) -> None:
        if self._drawn:
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = False


CSV_GAINS_PREFIX = "gain_"


def write_points_csv(points: list[dict[str, Any]], f: IO[str]) -> None:
    """One row per evaluated run: index, candidate, trial, each gain (gain_<name>), payload, plant draw,
    nu, omega, J, RMS and max error; a robust job's draws add plant_<name> columns."""
    gains = sorted({name for p in points for name in p["gains"]})
    plants = sorted({name for p in points for name in (p.get("plant") or {})})
    columns = ["idx", "candidate", "trial", *(CSV_GAINS_PREFIX + g for g in gains), "payload_kg", "draw"]
    columns += [f"plant_{name}" for name in plants]
    columns += ["nu", "omega", "j", "rms_error_deg", "max_error_deg"]
    writer = csv.writer(f)
    writer.writerow(columns)
    for p in points:
        row = [p["idx"], p["candidate"], p["trial"], *(p["gains"].get(g) for g in gains), p["payload_kg"], p["draw"]]
        row += [(p.get("plant") or {}).get(name) for name in plants]
        row += [p["nu"], p["omega"], p["j"], p["rms_error_deg"], p["max_error_deg"]]
        writer.writerow(["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row])


def _validation_text(exc: Exception) -> str:
    from pydantic import ValidationError

    if isinstance(exc, ValidationError):
        return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'value'}: {e['msg']}" for e in exc.errors())
    return str(exc)
