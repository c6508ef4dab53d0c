"""What every claim module shares: the row, the grading and the registry the report reads.

A claim is a function of a Study returning a Claim; `@register` adds it to REGISTRY in the order the
modules define them (app/report/claims/__init__.py imports the modules figure by figure).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any, overload

import numpy as np

from app.report.study import EXPERIMENT_PAYLOADS, Run, Study

YES, PARTLY, NO = "yes", "partly", "no"
# a row whose claim the simulation cannot decide: shown with its number, counted apart, never "yes"
UNTESTABLE = "not testable in simulation"


@dataclass(frozen=True)
class Claim:
    key: str
    figure: str
    plant: str
    paper: str  # the paper's words or figure
    criterion: str  # yes if ...; partly if ...
    measured: str
    verdict: str
    why: str  # one sentence for a "partly" or "no": which part of the model, which unknown of the rig
    # true when a model constant the paper does not give was chosen so that this very figure appears
    # (docs/model.md names which): such a row shows the model can be made to agree, it predicts nothing
    calibrated: bool = False
    seeds: tuple[int, ...] = ()  # the sensor-noise seeds the verdict was taken over
    seed_verdicts: tuple[str, ...] = ()  # one per seed
    seed_measured: tuple[str, ...] = ()  # the measured text of each seed: the spread

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


ClaimFunction = Callable[..., Claim]


@dataclass(frozen=True)
class Entry:
    fn: ClaimFunction
    calibrated: bool

    def __call__(self, study: Any) -> Claim:
        return replace(self.fn(study), calibrated=self.calibrated)


REGISTRY: list[Entry] = []


@overload
def register(fn: ClaimFunction) -> ClaimFunction: ...
@overload
def register(*, calibrated: bool) -> Callable[[ClaimFunction], ClaimFunction]: ...
def register(
    fn: ClaimFunction | None = None, *, calibrated: bool = False
) -> ClaimFunction | Callable[[ClaimFunction], ClaimFunction]:
    """Add a claim function to the report, after those registered before it; `calibrated=True` marks a
    row whose figure a model constant was tuned to produce."""

    def add(f: ClaimFunction) -> ClaimFunction:
        if any(e.fn.__name__ == f.__name__ and e.fn.__module__ == f.__module__ for e in REGISTRY):
            raise ValueError(f"claim {f.__module__}.{f.__name__} registered twice")
        REGISTRY.append(Entry(f, calibrated))
        return f

    return add(fn) if fn is not None else add


def over_seeds(seeds: tuple[int, ...], per_seed: list[list[Claim]]) -> list[Claim]:
    """One row per claim from its rows at each seed: the verdict the seeds agree on, or "partly" with
    "depends on the seed" when they do not. The measured text shown is the first seed's."""
    rows = []
    for same in zip(*per_seed, strict=True):
        first = same[0]
        if any(c.key != first.key for c in same):
            raise ValueError("the seeds' claim lists differ")
        verdicts = tuple(c.verdict for c in same)
        if len(set(verdicts)) == 1:
            verdict, why = first.verdict, first.why
        else:
            spread = ", ".join(
                f"{v} at seed{'s' if verdicts.count(v) > 1 else ''} "
                + ", ".join(str(s) for s, w in zip(seeds, verdicts, strict=True) if w == v)
                for v in dict.fromkeys(verdicts)
            )
            reason = next(c.why for c in same if c.why)
            verdict, why = PARTLY, f"depends on the seed ({spread}); where it fails: {reason}"
        rows.append(
            replace(
                first,
                verdict=verdict,
                why=why,
                seeds=tuple(seeds),
                seed_verdicts=verdicts,
                seed_measured=tuple(c.measured for c in same),
            )
        )
    return rows


def grade(yes: bool, partly: bool = False) -> str:
    return YES if yes else PARTLY if partly else NO


def _claim(
    key: str, figure: str, plant: str, paper: str, criterion: str, measured: str, verdict: str, why: str
) -> Claim:
    return Claim(key, figure, plant, paper, criterion, measured, verdict, "" if verdict == YES else why)


def _phase(r: Run, name: str) -> float:
    return r.metrics.phases[name].rms_error_deg


def _pressure_following(r: Run) -> float:
    """RMS of measured minus desired pressure over the run, as a fraction of the peak desired pressure."""
    res = r.result
    return float(np.sqrt(np.mean((res.pressure_measured - res.pressure_desired) ** 2)) / np.max(res.pressure_desired))


def _hold_pressure_kpa(r: Run) -> float:
    """Mean measured pressure over the last 2 s of the hold [kPa]."""
    hold = r.result.trajectory.phase("hold")
    window = (r.result.t >= hold.end_s - 2.0) & (r.result.t < hold.end_s)
    return float(np.mean(r.result.pressure_measured[window]) / 1e3)


def _fmt_list(values: list[float], unit: str, digits: int = 2) -> str:
    return ", ".join(f"{v:.{digits}f}{unit}" for v in values)


def _pid(s: Study) -> list[Run]:
    """PID alone on the rig stand-in at the experimental payloads (Figs 10-12)."""
    return [s.get(s.rig_plant, "pid", p) for p in EXPERIMENT_PAYLOADS]
