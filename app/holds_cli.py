"""`pamlab payload-holds`: the holds a rig's payload estimate is calibrated on, found in its recorded runs.

The runs come from the service's database (--db URL) or a JSON file of runs (--runs-file F), as for
`pamlab identify` (app/identify_cli.py). Each still stretch of a run (pamcore/still_holds.py) gives a hold
with the payload the run recorded: pick runs that had known weights on the arm. --out writes the file that
PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE names (app/rig/payload_holds.py); the answer says how many holds each run
gave and what the control process will calibrate from them.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from app.identify_cli import add_run_source, db_runs, file_runs, run_ids
from pamcore.params import ParameterError


def add_parser(sub: Any, handler: Callable[[argparse.Namespace], None]) -> None:
    p = sub.add_parser(
        "payload-holds", help="find the payload estimate's calibration holds in recorded runs (docs/modbus.md)"
    )
    add_run_source(p)
    p.add_argument("--runs", type=run_ids, required=True, help="ids of runs with known payloads on the arm: 1,2,3")
    p.add_argument("--out", required=True, help="the holds file to write (PAMLAB_MODBUS_PAYLOAD_HOLDS_FILE)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(handler=handler)


def run_payload_holds(args: argparse.Namespace, usage_error: type[Exception]) -> dict[str, Any]:
    from app.control.proc.adaptive import calibrated_on
    from app.rig.payload_holds import HoldsError, holds_from_runs, write_holds

    try:
        runs = file_runs(Path(args.runs_file), args.runs) if args.runs_file else db_runs(args.db, args.runs)
        holds, found = holds_from_runs(runs)
    except ParameterError as exc:
        raise usage_error(f"{exc.field}: {exc.reason}") from None
    except HoldsError as exc:
        raise usage_error(f"--runs: {exc}") from None
    try:
        write_holds(Path(args.out), holds)
    except OSError as exc:
        raise usage_error(f"--out: {exc}") from None
    fitted = calibrated_on(tuple(holds))
    return {
        "holds": len(holds),
        "per_run": {f"run {k}": n for k, n in found.items()},
        "payloads_kg": sorted({round(h[3], 3) for h in holds}),
        "angles_deg": [round(math.degrees(h[0]), 2) for h in holds],
        "force_scale": fitted.force_scale,
        "low_pressure_deficit_kpa": fitted.low_pressure_deficit_pa / 1e3,
        "model_sigma_kg": fitted.model_sigma_kg,
        "out": str(args.out),
    }
