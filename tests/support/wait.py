"""Waiting in tests without sleeping a fixed time: poll a predicate until it holds or a deadline passes;
for a run or a tuning job, until it has ended."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

import httpx

T = TypeVar("T")


def wait_for(predicate: Callable[[], T], timeout_s: float, period_s: float = 0.02) -> T:
    """The predicate's first truthy value; AssertionError when it gives none within timeout_s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period_s)
    raise AssertionError(f"not within {timeout_s} s")


RUN_BUSY = ("pending", "running")
JOB_BUSY = ("queued", "running")  # a tuning job, a model's fit


def settled(client: httpx.Client, path: str, busy: tuple[str, ...], timeout_s: float, period_s: float = 0.1) -> dict:
    """The record at `path` (GET, JSON with a status) once its status is none of `busy`."""
    last: dict = {}

    def done() -> dict | None:
        nonlocal last
        last = client.get(path).json()
        return last if last.get("status") not in busy else None

    try:
        return wait_for(done, timeout_s, period_s)
    except AssertionError:
        raise AssertionError(f"{path} still {last.get('status')!r} after {timeout_s} s: {last}") from None


def run_ended(client: httpx.Client, run_id: int, timeout_s: float = 120.0, period_s: float = 0.1) -> dict:
    """A run's record once it is no longer pending or running (completed, failed, aborted, stopped)."""
    return settled(client, f"/api/runs/{run_id}", RUN_BUSY, timeout_s, period_s)


def job_ended(client: httpx.Client, job_id: int, timeout_s: float = 120.0, period_s: float = 0.1) -> dict:
    """A tuning job's record once it is no longer queued or running."""
    return settled(client, f"/api/tuning/{job_id}", JOB_BUSY, timeout_s, period_s)
