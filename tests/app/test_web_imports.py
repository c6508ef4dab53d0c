"""The web process's modules, imported in a fresh interpreter as `pamlab serve` imports them, bring in no
fitting: pamcore.identify's fit (scipy.optimize, scipy.stats) costs seconds of import and runs only when a
model is fitted (app/services/model_fit.py) or a twin replayed; the web start does not pay it. Mirrors the
control process's check (tests/app/control/proc/test_process_imports.py)."""

from __future__ import annotations

from tests.support.imports import among, imported_modules

ENTRIES = ("app.cli", "app.main", "app.wiring")
HEAVY = ("scipy.optimize", "scipy.stats", "pamcore.identify.fit", "pamcore.identify.problem", "pamcore.identify.starts")


def test_the_web_process_imports_no_fitting_at_its_start():
    loaded = imported_modules(ENTRIES, ("scipy", "pamcore", "app"))
    assert among(loaded, HEAVY) == []
    # the probe did import the twin's services and what they check requests with
    assert {"app.services.models", "app.services.replay", "pamcore.identify.parameters"} <= set(loaded)
