"""What the `pamlab` subcommands share: argument types that refuse bad input, and how results print.

Bad input raises UsageError (or argparse.ArgumentTypeError while parsing): app/cli/__init__.py prints it
with the argument's name and exits with code 2.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from pydantic import ValidationError

from app.arg_types import finite
from app.schemas.motion import PayloadChangeSpec
from app.simulation import json_safe


class UsageError(Exception):
    """Bad command-line input: reported with exit code 2."""


def gain(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"{text!r} is not NAME=VALUE")
    return name.strip(), finite(value)


def pairs(text: str) -> list[tuple[float, float]]:
    out = []
    for item in text.split(","):
        t, sep, a = item.partition(":")
        if not sep:
            raise argparse.ArgumentTypeError(f"{item!r} is not TIME_S:ANGLE_DEG")
        out.append((finite(t), finite(a)))
    return out


def payload_change(text: str) -> PayloadChangeSpec:
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"{text!r} is not TIME_S:PAYLOAD_KG[:RAMP_S]")
    values = [finite(p) for p in parts]
    try:
        return PayloadChangeSpec(time_s=values[0], payload_kg=values[1], ramp_s=values[2] if len(values) == 3 else 2.0)
    except ValidationError as exc:
        raise argparse.ArgumentTypeError(validation_text(exc)) from None


def validation_text(exc: ValidationError) -> str:
    return "; ".join(f"{'.'.join(str(p) for p in e['loc']) or 'value'}: {e['msg']}" for e in exc.errors())


def print_result(payload: dict[str, Any], as_json: bool) -> None:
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


def plant_overrides(preset: str, plant_file: str | None) -> dict[str, Any]:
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
