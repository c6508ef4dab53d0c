"""What every claim module shares: the row, the grading and the registry the report reads.

A claim is a function of a Study returning a Claim; `@register` adds it to REGISTRY in the order the
modules define them (app/report/claims/__init__.py imports the modules figure by figure).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from app.report.study import EXPERIMENT_PAYLOADS, Run, Study

YES, PARTLY, NO = "yes", "partly", "no"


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

    def as_dict(self) -> dict[str, str]:
        return asdict(self)


ClaimFunction = Callable[..., Claim]
REGISTRY: list[ClaimFunction] = []


def register(fn: ClaimFunction) -> ClaimFunction:
    """Add a claim function to the report, after those registered before it."""
    if any(f.__name__ == fn.__name__ and f.__module__ == fn.__module__ for f in REGISTRY):
        raise ValueError(f"claim {fn.__module__}.{fn.__name__} registered twice")
    REGISTRY.append(fn)
    return fn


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
