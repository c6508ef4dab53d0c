"""pamcore: the numerics of pamlab (plant, controllers, trajectories, simulation, metrics).

Pure numerics: numpy, scipy and numba; no I/O, clocks or web. The one exception is below.
"""

import hashlib
import os
from pathlib import Path

import numba


def _key_jit_cache_by_source() -> None:
    # numba's on-disk cache checks only the decorated function's own file, so a kernel that inlines an
    # edited function from another module would load stale machine code. Keying the cache folder by a
    # hash of the whole package makes any edit start a fresh cache.
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    sources = sorted(Path(__file__).parent.rglob("*.py"))
    digest = hashlib.sha256(b"".join(p.read_bytes() for p in sources)).hexdigest()[:16]
    base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    numba.config.CACHE_DIR = str(base / "pamlab" / "numba" / digest)  # type: ignore[attr-defined]


_key_jit_cache_by_source()
