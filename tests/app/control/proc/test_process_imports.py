"""The control process's entry module, imported in a fresh interpreter, brings in no scoring or fitting:
scipy's signal, integrate, optimize and stats (and pamcore.metrics, which uses them) cost the process most
of its import time and serve nothing in a tick. numba itself imports scipy's core: `scipy` and `scipy._lib`
are allowed."""

from __future__ import annotations

from tests.support.imports import among, imported_modules

ENTRY = "app.control.proc.process"
HEAVY = ("scipy.signal", "scipy.integrate", "scipy.optimize", "scipy.stats", "pamcore.metrics")


def test_the_control_process_imports_no_scipy_beyond_its_core():
    loaded = imported_modules([ENTRY], ("scipy", "pamcore"))
    assert among(loaded, HEAVY) == []
    assert "pamcore.controllers" in loaded  # the probe did import the control process's dependencies
