"""The control process's entry module, imported in a fresh interpreter, brings in no scoring or fitting:
scipy's signal, integrate, optimize and stats (and pamcore.metrics, which uses them) cost the process most
of its import time and serve nothing in a tick. numba itself imports scipy's core: `scipy` and `scipy._lib`
are allowed."""

from __future__ import annotations

import json
import subprocess
import sys

ENTRY = "app.control.proc.process"
HEAVY = ("scipy.signal", "scipy.integrate", "scipy.optimize", "scipy.stats", "pamcore.metrics")


def test_the_control_process_imports_no_scipy_beyond_its_core():
    probe = (
        f"import sys, json; import {ENTRY}; "
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'pamcore'))))"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=True)
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    heavy = [m for m in loaded if any(m == h or m.startswith(h + ".") for h in HEAVY)]
    assert heavy == []
    assert "pamcore.controllers" in loaded  # the probe did import the control process's dependencies
