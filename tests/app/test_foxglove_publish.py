"""app/foxglove_live.py in this process: ring rows in, Foxglove WebSocket protocol messages out (a
`websockets` client on the SDK's server), on the MCAP export's channels."""

from __future__ import annotations

import asyncio
import json
import math
import struct
import time
from collections.abc import Iterator

import numpy as np
import pytest
import websockets

from app.control.shared import commands as c
from app.control.shared.ring import FIELDS, INDEX
from app.control.shared.safety import State
from app.foxglove_live import FoxgloveLive
from app.services.mcap_export import EVENTS_TOPIC, SIGNAL_GROUPS, signal_schema
from tests.support.wait import wait_for

DT = 1e-3
WALL0 = 1_790_000_000.0
SUBPROTOCOL = websockets.Subprotocol("foxglove.sdk.v1")


@pytest.fixture
def live() -> Iterator[FoxgloveLive]:
    server = FoxgloveLive(0, DT)
    server.start()
    yield server
    server.stop()


def rows(first_tick: int, n: int, angle_deg: float, run_id: int = 0) -> np.ndarray:
    out = np.zeros((n, len(FIELDS)))
    ticks = np.arange(first_tick, first_tick + n)
    out[:, INDEX["tick"]] = ticks
    out[:, INDEX["t"]] = ticks * DT
    out[:, INDEX["wall"]] = WALL0 + ticks * DT
    out[:, INDEX["state"]] = int(State.RUNNING if run_id else State.IDLE)
    out[:, INDEX["run_id"]] = run_id
    out[:, INDEX["theta"]] = math.radians(angle_deg)
    out[:, INDEX["theta_d"]] = math.nan  # no reference: null, as in the export
    return out


async def subscribe(ws: websockets.ClientConnection, topic: str) -> dict:
    channels: dict[str, dict] = {}
    while len(channels) < len(SIGNAL_GROUPS) + 1:
        message = json.loads(await asyncio.wait_for(ws.recv(), 5))
        if message["op"] == "advertise":
            channels.update({ch["topic"]: ch for ch in message["channels"]})
    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 3, "channelId": channels[topic]["id"]}]}))
    return channels


async def messages(ws: websockets.ClientConnection, count: int) -> list[tuple[int, dict]]:
    out = []
    while len(out) < count:
        frame = await asyncio.wait_for(ws.recv(), 5)
        if isinstance(frame, bytes) and frame[0] == 0x01:
            subscription, log_time = struct.unpack_from("<IQ", frame, 1)
            assert subscription == 3
            out.append((log_time, json.loads(frame[13:])))
    return out


def test_rows_reach_a_subscriber_as_the_exports_messages(live: FoxgloveLive):
    async def scenario() -> tuple[dict, list[tuple[int, dict]], list[tuple[int, dict]]]:
        async with websockets.connect(f"ws://127.0.0.1:{live.port}/", subprotocols=[SUBPROTOCOL]) as ws:
            live.relay_opened()  # as /ws/foxglove does for a signed-in client
            channels = await subscribe(ws, "/pamlab/angle")
            angle = next(ch for ch, _ in live._signals if ch.topic() == "/pamlab/angle")
            await asyncio.to_thread(wait_for, angle.has_sinks, 5.0)
            live.on_rows(rows(0, 30, 42.0))  # ticks 0..29: 0, 10 and 20 are sent (100 Hz)
            idle = await messages(ws, 3)
            live.on_message(c.Event("run_started", 100, WALL0 + 0.1, "ada", 7, {}))
            live.on_rows(rows(100, 21, 43.5, run_id=7))
            running = await messages(ws, 3)
            live.relay_closed()
            return channels, idle, running

    channels, idle, running = asyncio.run(scenario())
    assert set(channels) == {*SIGNAL_GROUPS, EVENTS_TOPIC}
    name, fields = SIGNAL_GROUPS["/pamlab/angle"]
    assert channels["/pamlab/angle"]["schemaName"] == name
    assert json.loads(channels["/pamlab/angle"]["schema"]) == signal_schema(name, fields)
    assert [m["tick"] for _, m in idle] == [0, 10, 20]
    assert all(m["angle_deg"] == pytest.approx(42.0, abs=1e-9) and m["angle_desired_deg"] is None for _, m in idle)
    assert [t for t, _ in idle] == [round((WALL0 + k * DT) * 1e9) for k in (0, 10, 20)]  # the samples' wall clock
    assert [m["t_s"] for _, m in idle] == pytest.approx([0.0, 0.01, 0.02])  # outside a run: the control clock
    assert [m["tick"] for _, m in running] == [100, 110, 120]
    assert [m["t_s"] for _, m in running] == pytest.approx([0.0, 0.01, 0.02])  # from the run's start
    assert running[0][1]["angle_deg"] == pytest.approx(43.5, abs=1e-9)


def test_nothing_is_published_without_a_signed_in_client(live: FoxgloveLive):
    async def scenario() -> int:
        async with websockets.connect(f"ws://127.0.0.1:{live.port}/", subprotocols=[SUBPROTOCOL]) as ws:
            await subscribe(ws, "/pamlab/angle")
            angle = next(ch for ch, _ in live._signals if ch.topic() == "/pamlab/angle")
            await asyncio.to_thread(wait_for, angle.has_sinks, 5.0)
            live.on_rows(rows(0, 30, 42.0))  # a direct connection to the loopback port: no relay, no data
            live.on_message(c.Event("state", 5, time.time(), "ada", None, {"old": "IDLE", "new": "ESTOP"}))
            return live.published

    assert asyncio.run(scenario()) == 0
