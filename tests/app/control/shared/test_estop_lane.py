"""The e-stop's lane (app/control/shared/estop_lane.py): in the pipe when send returns, taken in order, a
full or closed lane refused whole and at once, and its wait ends when an e-stop comes."""

from __future__ import annotations

import threading
import time

import pytest

from app.control.shared import commands as c
from app.control.shared.estop_lane import EStopLane, Full


def test_sent_estops_are_in_the_lane_at_once_and_read_in_order_up_to_the_limit():
    lane = EStopLane()
    try:
        for i in range(3):
            lane.send(c.Envelope(i, c.EStop(f"user{i}")))
        assert not lane.empty()  # no feeder thread between the send and the pipe
        assert [e.id for e in lane.read(2)] == [0, 1]
        taken = lane.read(5)
        assert [(e.id, e.command.actor) for e in taken] == [(2, "user2")]
        assert lane.empty() and lane.read(5) == []
    finally:
        lane.close()


def test_a_full_lane_refuses_at_once_and_keeps_every_frame_whole():
    lane = EStopLane()
    try:
        sent = 0
        with pytest.raises(Full, match="not taken"):
            while sent < 100_000:
                lane.send(c.Envelope(sent, c.EStop("u")))
                sent += 1
        assert sent > 100  # a pipe's worth
        assert [e.id for e in lane.read(sent + 1)] == list(range(sent))
    finally:
        lane.close()
    with pytest.raises(Full, match="gone"):
        lane.send(c.Envelope(0, c.EStop("u")))


def test_the_wait_ends_when_an_estop_comes_and_not_before():
    lane = EStopLane()
    try:
        assert lane.wait(0.01) is False
        threading.Timer(0.05, lambda: lane.send(c.Envelope(1, c.EStop("u")))).start()
        started = time.monotonic()
        assert lane.wait(5.0) is True
        assert time.monotonic() - started < 2.0  # woken by it, not at the end of the wait
    finally:
        lane.close()
