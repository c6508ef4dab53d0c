"""Shared load of the service benchmarks: CPU hogs, a load of WebSocket clients and status polling, a
headless browser on the panel (the service itself: bench/service.py)."""

from __future__ import annotations

import asyncio
import contextlib
import json
import multiprocessing as mp
import threading
import time
from collections.abc import Iterator

import httpx
import websockets
from service import PASSWORD, Service


def _spin() -> None:
    while True:
        pass


@contextlib.contextmanager
def cpu_hogs(count: int) -> Iterator[None]:
    hogs = [mp.get_context("spawn").Process(target=_spin, daemon=True) for _ in range(count)]
    for hog in hogs:
        hog.start()
    try:
        yield
    finally:
        for hog in hogs:
            hog.terminate()
            hog.join(5)


async def websocket_clients(svc: Service, count: int, seconds: float, rate_hz: float = 50.0) -> int:
    url = svc.base.replace("http", "ws") + f"/ws/telemetry?rate_hz={rate_hz}"

    async def one() -> int:
        received = 0
        async with websockets.connect(url, max_size=None) as ws:
            await ws.send(json.dumps({"token": svc.token}))  # signed in by the first message
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                try:
                    message = json.loads(await asyncio.wait_for(ws.recv(), timeout=1.0))
                except TimeoutError:
                    continue
                if message["type"] == "telemetry":
                    received += len(message["samples"])
        return received

    return sum(await asyncio.gather(*[one() for _ in range(count)]))


async def poll_status(svc: Service, per_second: float, seconds: float, pollers: int = 5) -> int:
    """GET /api/status at `per_second` in all, from several clients so one slow answer does not lower it."""

    async def one(http: httpx.AsyncClient, rate: float) -> int:
        done = 0
        end = time.monotonic() + seconds
        next_at = time.monotonic()
        while time.monotonic() < end:
            (await http.get("/api/status")).raise_for_status()
            done += 1
            next_at += 1.0 / rate
            await asyncio.sleep(max(0.0, next_at - time.monotonic()))
        return done

    async with httpx.AsyncClient(base_url=svc.base, headers=svc.headers) as http:
        return sum(await asyncio.gather(*[one(http, per_second / pollers) for _ in range(pollers)]))


@contextlib.contextmanager
def browser_on_panel(svc: Service) -> Iterator[None]:
    """Debian's Chromium, headless, signed in on the panel and watching the live plots (on a thread of
    its own: Playwright's sync API keeps an event loop of its own)."""
    done = threading.Event()
    opened = threading.Event()

    def watch() -> None:
        from playwright.sync_api import sync_playwright

        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path="/usr/bin/chromium",
                args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"],
            )
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            # the 3D view on, as an operator may choose: without a GPU it is the panel's largest load
            page.add_init_script("localStorage.setItem('pamlab.view3d', 'on')")
            page.goto(svc.base + "/")
            with contextlib.suppress(Exception):
                page.fill("input[name=username]", "admin")
                page.fill("input[name=password]", PASSWORD)
                page.click("#signin-form button")
            opened.set()
            while not done.wait(1.0):
                page.wait_for_timeout(10)  # let the page's own loop run (plots, WebSocket)
            browser.close()

    thread = threading.Thread(target=watch, daemon=True)
    thread.start()
    opened.wait(60.0)
    try:
        yield
    finally:
        done.set()
        thread.join(30.0)
