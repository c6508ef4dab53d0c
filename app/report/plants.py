"""Plants a report study runs by name: the presets, and for the length of a `with named_plants(...)` any
other PlantParams under a name of its own (an identified twin, app/report/twin_vs_rig.py), so that it runs
through the same study functions (app/report/study.py) as a preset."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager

from pamcore.plant import PLANT_PRESETS, PlantParams, plant_preset

_NAMED: dict[str, PlantParams] = {}


def plant_of(name: str) -> PlantParams:
    """The plant a study names: one given to named_plants, else the preset."""
    return _NAMED[name] if name in _NAMED else plant_preset(name)


@contextmanager
def named_plants(plants: Mapping[str, PlantParams]) -> Iterator[None]:
    """Let the study run `plants` by name (not a preset's name) until the block ends."""
    clash = set(plants) & (set(PLANT_PRESETS) | set(_NAMED))
    if clash:
        raise ValueError(f"already a plant's name: {sorted(clash)}")
    _NAMED.update(plants)
    try:
        yield
    finally:
        for name in plants:
            _NAMED.pop(name, None)
