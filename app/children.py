"""Ending the web process's multiprocessing children (the control process) that a stop did not end.

multiprocessing's exit handler joins every child without a time limit, after a SIGTERM that a control
process in its warm-up only notes (app.control.proc.process: the loop acts on it at its next tick): a start
that failed while the control process was still warming up, a minute and more on a loaded machine, would
keep `pamlab serve` and its children alive for as long.
"""

from __future__ import annotations

import multiprocessing
from typing import Any

GRACE_S = 1.0


def end_process(process: Any, grace_s: float = GRACE_S) -> bool:
    """SIGTERM, and SIGKILL if it is still alive grace_s later; True if it had to be killed.

    Safe for a control process that never reported ready: until then it runs its warm-up on a private
    simulator, or has just opened the driver, whose first command is the safe output; once its loop runs,
    the SIGTERM ends it through its safe exit within a tick."""
    if not process.is_alive():
        return False
    process.terminate()
    process.join(grace_s)
    if not process.is_alive():
        return False
    process.kill()
    process.join(5.0)
    return True


def end_children(grace_s: float = GRACE_S) -> list[str]:
    """end_process for every multiprocessing child still alive; the names of those killed."""
    return [child.name for child in multiprocessing.active_children() if end_process(child, grace_s)]
