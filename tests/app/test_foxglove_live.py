"""Foxglove live: a Foxglove WebSocket protocol client, signed in through /ws/foxglove, sees the MCAP
export's channels and schemas and receives the arm's angle."""

from __future__ import annotations

import asyncio
import itertools
import json
import struct
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import websockets

from app.services.mcap_export import EVENTS_TOPIC, SIGNAL_GROUPS, signal_schema
from tests.app.conftest import Server, free_port, start_server, stop_server

SUBPROTOCOL = websockets.Subprotocol("foxglove.sdk.v1")  # what the SDK's server speaks
MESSAGE_DATA = 0x01  # opcode of a binary message: u32 subscription id, u64 log time (ns), payload


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    folder: Path = tmp_path_factory.mktemp("foxglove")
    srv = start_server(
        f"sqlite:///{folder / 'pamlab.db'}", folder / "serve.log", env={"PAMLAB_FOXGLOVE_PORT": str(free_port())}
    )
    yield srv
    stop_server(srv)


def _url(server: Server, ticket: str | None) -> str:
    base = server.url.replace("http", "ws") + "/ws/foxglove"
    return f"{base}?ticket={ticket}" if ticket is not None else base


def _ticket(server: Server, token: str) -> str:
    return server.client(token).post("/api/ws-ticket").json()["ticket"]


async def _angle_messages(url: str, count: int) -> tuple[dict, list[tuple[int, dict]]]:
    """The advertised channels by topic, and `count` messages of /pamlab/angle: (log time ns, message)."""
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], open_timeout=10) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        channels: dict[str, dict] = {}
        while "/pamlab/angle" not in channels:
            message = json.loads(await asyncio.wait_for(ws.recv(), 10))
            if message["op"] == "advertise":
                channels.update({c["topic"]: c for c in message["channels"]})
        await ws.send(
            json.dumps({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": channels["/pamlab/angle"]["id"]}]})
        )
        received: list[tuple[int, dict]] = []
        while len(received) < count:
            frame = await asyncio.wait_for(ws.recv(), 10)
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                assert subscription == 7
                received.append((log_time, json.loads(frame[13:])))
        return channels, received


def test_a_signed_in_client_sees_the_export_channels_and_receives_the_arm_angle(live_server: Server):
    viewer = live_server.add_user(live_server.client(live_server.token()), "fox-viewer", "viewer")
    channels, received = asyncio.run(_angle_messages(_url(live_server, _ticket(live_server, viewer)), 20))
    status = live_server.client(viewer).get("/api/status").json()
    assert set(channels) == {*SIGNAL_GROUPS, EVENTS_TOPIC}  # the MCAP export's channel names
    for topic, (name, fields) in SIGNAL_GROUPS.items():  # ... and its schemas
        assert channels[topic]["schemaName"] == name
        assert channels[topic]["encoding"] == "json" and channels[topic]["schemaEncoding"] == "jsonschema"
        assert json.loads(channels[topic]["schema"]) == signal_schema(name, fields)
    fields = {"t_s", "tick", *SIGNAL_GROUPS["/pamlab/angle"][1]}
    assert all(set(message) == fields for _, message in received)
    # the arm rests (no run): what Foxglove gets is the angle the API reads
    assert status["state"] == "IDLE"
    angles = [message["angle_deg"] for _, message in received]
    assert max(abs(a - status["angle_deg"]) for a in angles) < 0.5, (angles, status["angle_deg"])
    ticks = [message["tick"] for _, message in received]
    assert ticks == sorted(ticks) and len(set(ticks)) == len(ticks)
    # 100 Hz of the 1-kHz loop, stamped with the samples' wall clock as the export is
    assert all(b - a == 10 for a, b in itertools.pairwise(ticks) if b - a < 50)
    newest_ns = received[-1][0]
    assert abs(newest_ns / 1e9 - time.time()) < 5.0


def test_no_sign_in_no_foxglove(live_server: Server):
    async def refused(url: str, headers: dict[str, str] | None = None) -> int:
        with pytest.raises(websockets.InvalidStatus) as refusal:
            async with websockets.connect(url, subprotocols=[SUBPROTOCOL], additional_headers=headers):
                pass
        return refusal.value.response.status_code

    assert asyncio.run(refused(_url(live_server, None))) == 403
    assert asyncio.run(refused(_url(live_server, "not-a-ticket"))) == 403
    assert asyncio.run(refused(_url(live_server, None), {"Authorization": "Bearer not-a-token"})) == 403
    token = live_server.token()
    ticket = _ticket(live_server, token)
    url = _url(live_server, ticket)
    asyncio.run(_angle_messages(url, 1))
    assert asyncio.run(refused(url)) == 403  # a ticket is good for one connection
    foreign = {"Origin": "https://elsewhere.example"}
    assert asyncio.run(refused(_url(live_server, _ticket(live_server, token)), foreign)) == 403


def test_a_bearer_header_signs_in_and_the_connection_ends_with_the_session(live_server: Server):
    admin = live_server.client(live_server.token())
    token = live_server.add_user(admin, "fox-leaving", "viewer")

    async def watch() -> str:
        url = _url(live_server, None)
        async with websockets.connect(
            url, subprotocols=[SUBPROTOCOL], additional_headers={"Authorization": f"Bearer {token}"}
        ) as ws:
            await asyncio.wait_for(ws.recv(), 10)  # serverInfo: signed in
            await asyncio.to_thread(lambda: admin.delete("/api/users/fox-leaving").raise_for_status())
            deadline = time.monotonic() + 15
            with pytest.raises(websockets.ConnectionClosed) as closed:
                while time.monotonic() < deadline:
                    await asyncio.wait_for(ws.recv(), deadline - time.monotonic())
            assert closed.value.rcvd is not None
            return closed.value.rcvd.reason

    assert asyncio.run(watch()) == "user removed"
