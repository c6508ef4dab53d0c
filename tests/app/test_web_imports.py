"""The web process's modules, imported in a fresh interpreter as `pamlab serve` imports them, bring in no
fitting: pamcore.identify's fit (scipy.optimize, scipy.stats) costs seconds of import and runs only when a
model is fitted (app/services/model_fit.py) or a twin replayed; the web start does not pay it. Mirrors the
control process's check (tests/app/control/proc/test_process_imports.py)."""

from __future__ import annotations

import json
import subprocess
import sys

ENTRIES = ("app.cli", "app.main", "app.wiring")
HEAVY = ("scipy.optimize", "scipy.stats", "pamcore.identify.fit", "pamcore.identify.problem", "pamcore.identify.starts")


def test_the_web_process_imports_no_fitting_at_its_start():
    probe = (
        f"import sys, json; import {', '.join(ENTRIES)}; "
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('scipy', 'pamcore', 'app'))))"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=True)
    loaded = json.loads(done.stdout.strip().splitlines()[-1])
    heavy = [m for m in loaded if any(m == h or m.startswith(h + ".") for h in HEAVY)]
    assert heavy == []
    # the probe did import the twin's services and what they check requests with
    assert {"app.services.models", "app.services.replay", "pamcore.identify.parameters"} <= set(loaded)
