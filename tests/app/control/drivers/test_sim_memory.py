"""The simulated arm outlives its control process: a driver opened on the same rig resumes the arm."""

from __future__ import annotations

import math
import uuid

import numpy as np

from app.control.drivers.sim import SimulatorDriver
from app.control.drivers.sim_memory import ArmMemory, forget_arm, segment_name


def test_a_second_driver_on_the_same_rig_finds_the_arm_where_the_first_left_it() -> None:
    rig = f"test-{uuid.uuid4().hex[:8]}"
    try:
        first = SimulatorDriver(dt=1e-3, rest_angle_rad=math.radians(10), memory=ArmMemory(rig))
        assert not first.resumed
        first.attach_payload(23.0)
        for _ in range(3000):
            first.read(1e-3)
            first.write(2.5)  # the valve open: the arm rises
        left_at = first.rig.theta
        assert math.degrees(left_at) > 20.0
        # killed: no close(), as kill -9 leaves it
        second = SimulatorDriver(dt=1e-3, rest_angle_rad=math.radians(10), memory=ArmMemory(rig))
        assert second.resumed and second.info()["resumed"]
        assert second.rig.theta == left_at and second.rig.payload_kg == 23.0
        # a third, on another rig, starts at rest
        other = SimulatorDriver(dt=1e-3, rest_angle_rad=math.radians(10), memory=ArmMemory(rig + "-b"))
        assert not other.resumed and other.rig.theta == math.radians(10)
        other.close()
        second.close()
    finally:
        forget_arm(rig)
        forget_arm(rig + "-b")
    fresh = ArmMemory(rig)
    try:
        assert fresh.stored() is None  # forgotten: the next driver puts the arm at rest
    finally:
        fresh.close()
        forget_arm(rig)


def test_a_half_written_segment_is_not_taken_for_an_arm() -> None:
    rig = f"test-{uuid.uuid4().hex[:8]}"
    memory = ArmMemory(rig)
    try:
        memory.state[:] = np.nan
        assert memory.stored() is None  # no magic yet
        memory.state[:] = 1.0
        assert memory.stored() is None
        memory.written()
        stored = memory.stored()
        assert stored is not None and np.all(stored == 1.0)
        assert segment_name(rig).startswith("pamlab-simarm-")
    finally:
        memory.close()
        forget_arm(rig)
