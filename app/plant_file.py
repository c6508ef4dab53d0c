"""Plant files: a JSON object of PlantParams overrides on a preset (pamcore/plant_file.py, docs/identification.md).

Read here (pamcore does no I/O) by `pamlab simulate --plant-file`, `pamlab rig-emulator --plant-file` and
the service's simulator (PAMLAB_SIM_PLANT_FILE). A file that cannot be read, is not strict JSON (NaN and
Infinity are refused), or names a field that does not exist or a value out of bounds raises
PlantFileError with the field and the reason.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pamcore.params import ParameterError
from pamcore.plant import PlantParams, plant_preset
from pamcore.plant_file import plant_with_overrides

MAX_FILE_BYTES = 1 << 20


class PlantFileError(ParameterError):
    """A plant file that cannot be used: `field` is the offending path (or "plant_file"), `reason` why."""


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a number JSON allows")


def parse_plant_overrides(text: str) -> dict[str, Any]:
    """The overrides object of a plant file's text (not yet checked against a preset)."""
    try:
        data = json.loads(text, parse_constant=_refuse_constant)
    except ValueError as exc:
        raise PlantFileError("plant_file", f"not valid JSON: {exc}") from None
    if not isinstance(data, dict):
        raise PlantFileError("plant_file", f"must be a JSON object of parameter names, got {type(data).__name__}")
    return data


def read_plant_overrides(path: Path | str) -> dict[str, Any]:
    path = Path(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise PlantFileError("plant_file", f"{path} is larger than {MAX_FILE_BYTES} bytes")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PlantFileError("plant_file", f"cannot read {path}: {exc}") from None
    return parse_plant_overrides(text)


def checked_plant(preset: str, overrides: dict[str, Any]) -> PlantParams:
    """The preset with the overrides; PlantFileError naming the field for an unknown name or a bad value."""
    try:
        return plant_with_overrides(plant_preset(preset), overrides)
    except ParameterError as exc:
        raise PlantFileError(exc.field, exc.reason) from None


def load_plant_file(preset: str, path: Path | str) -> tuple[PlantParams, dict[str, Any]]:
    """(the plant, its overrides) of a plant file on a preset, checked."""
    overrides = read_plant_overrides(path)
    return checked_plant(preset, overrides), overrides
