"""Identification: fit chosen plant parameters to recorded runs by bounded nonlinear least squares.

Each run's recorded valve command is replayed open loop through the simulator's own plant step
(pamcore.replay), and the replayed angle and pressure are compared with the measured ones over the whole
run: simulation error, not one-step-ahead prediction, so a model that fits drifts no more than the arm.
The fit starts from the base preset and from a few points around it (multi-start); each run's initial
angle, speed and pressure are fitted alongside (nuisance parameters, from the run's first samples).

The result carries simultaneous 95 % intervals from the Jacobian at the optimum (a Newey-West
covariance around (J^T J)^-1), and
which parameters the runs cannot identify: those in the Jacobian's numerical null space, or whose
interval spans more than a tenth of their range. Those are put back to the base value (not returned as
noise) and the rest are refitted. docs/identification.md describes the method and the parameters.

The fit itself (identify, Identification) is loaded on first use (PEP 562): pamcore.identify.fit and
.problem bring in scipy.optimize and scipy.stats, seconds of import, which a web process that only checks
a request's parameters or replays a run (app/services/models.py, app/services/replay.py) should not pay
at its start.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pamcore.identify.parameters import (
    DEFAULT_PARAMETERS,
    PARAMETERS,
    Parameter,
    check_bounds,
    check_parameters,
    parameter_values,
    plant_for,
)
from pamcore.identify.runs import (
    FIRST_SAMPLES,
    MIN_SAMPLES,
    RecordedRun,
    first_state,
    fit_initial_states,
    replay_run,
    rms_errors,
)

if TYPE_CHECKING:
    from pamcore.identify.fit import Identification, identify

__all__ = [
    "DEFAULT_PARAMETERS",
    "FIRST_SAMPLES",
    "MIN_SAMPLES",
    "PARAMETERS",
    "Identification",
    "Parameter",
    "RecordedRun",
    "check_bounds",
    "check_parameters",
    "first_state",
    "fit_initial_states",
    "identify",
    "parameter_values",
    "plant_for",
    "replay_run",
    "rms_errors",
]


def __getattr__(name: str) -> Any:
    if name in ("Identification", "identify"):
        from pamcore.identify import fit

        return getattr(fit, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
