"""What importing a process's entry modules brings in, seen in a fresh interpreter (this one has
imported everything the tests did): for the checks that a process pays no import it does not use."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Sequence


def imported_modules(entries: Sequence[str], roots: Sequence[str]) -> list[str]:
    """The modules under the top-level packages `roots` loaded once `entries` are imported."""
    probe = (
        f"import sys, json; import {', '.join(entries)}; "
        f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {tuple(roots)!r})))"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def among(loaded: Sequence[str], packages: Sequence[str]) -> list[str]:
    """The loaded modules that are one of packages or inside one."""
    return [m for m in loaded if any(m == p or m.startswith(p + ".") for p in packages)]
