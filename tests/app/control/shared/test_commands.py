"""Event kinds and refusal codes are enums on both sides of the queue (app/control/shared/commands.py):
whatever the loop sends carries one."""

from __future__ import annotations

import math
import pickle

import pytest

from app.control.drivers.sim import SimulatorDriver
from app.control.shared import commands as c
from pamcore.trajectory import lift_hold_return
from tests.support.loop import DT, LoopHarness

SHORT = lift_hold_return(rest_s=0.05, lift_s=0.2, hold_s=0.05, return_s=0.2, final_rest_s=0.05)


def test_every_message_of_a_session_carries_a_kind_or_code_of_the_enums():
    h = LoopHarness(SimulatorDriver(dt=DT, rest_angle_rad=math.radians(10.0), seed=2))
    script: list[c.Command] = [
        c.StartRun(1, SHORT, "ff+pid", {}, 10.0, "op"),
        c.SetGains({"k_p": 1.0}, "op"),
        c.SetController("ff+fuzzy", {}, "op"),
        c.SimPayload(12.0, 0.1, "op"),
        c.SetGains({"nonsense": 1.0}, "op"),  # refused: invalid
        c.Reset("op"),  # refused: nothing to reset
        c.Hold("presence lost"),
        c.Reset("op"),
        c.EStop("op"),
        c.Reset("op"),
    ]
    for command in script:
        h.step(commands=[command])
        h.step(30)
    events = h.events()
    refusals = [a for a in h.acks() if not a.ok]
    assert events and all(type(e.kind) is c.EventKind for e in events)
    assert {c.RefusalCode.INVALID, c.RefusalCode.STATE} <= {r.code for r in refusals}
    assert all(type(r.code) is c.RefusalCode for r in refusals)
    kinds = {e.kind for e in events}
    assert {c.EventKind.STATE, c.EventKind.RUN_STARTED, c.EventKind.GAIN_CHANGE, c.EventKind.PAYLOAD_CHANGE} <= kinds


@pytest.mark.parametrize("kind", list(c.EventKind))
def test_a_kind_crosses_the_queue_and_reaches_the_database_as_its_value(kind):
    event = pickle.loads(pickle.dumps(c.Event(kind, 1, 0.0, "control")))
    assert event.kind is kind and str(event.kind) == kind.value and f"{event.kind}" == kind.value
