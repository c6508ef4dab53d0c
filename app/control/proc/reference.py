"""What the loop tracks while the arm moves (a run, a lowering, a move, a run's positioning ramp), and the
bands that say when each is done."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from pamcore.trajectory import Trajectory

LOWERING_DONE_BAND_RAD = math.radians(2.0)
# a move ends closer: IDLE then closes the valve where the arm is, and the operator asked for that angle
MOVE_DONE_BAND_RAD = math.radians(0.5)
MOVE_SETTLE_S = 0.5  # ... and stays there this long: a valve closed on a rising arm lets it rise on (3 deg seen)
START_BAND_RAD = math.radians(3.0)  # a run starts only with the arm this close to its first angle
LOWERING_GRACE_S = 5.0


class Purpose(StrEnum):
    RUN = "run"
    LOWER = "lower"
    MOVE = "move"
    POSITION = "position"  # the ramp that brings the arm to a run's start


@dataclass
class ActiveReference:
    trajectory: Trajectory
    start_tick: int
    run_id: int | None  # None while lowering or moving
    purpose: Purpose = Purpose.RUN

    def sample(self, tick: int, dt: float) -> tuple[float, float, float, bool]:
        t = (tick - self.start_tick) * dt
        pos, vel, acc = self.trajectory.sample(np.array([t]))
        return float(pos[0]), float(vel[0]), float(acc[0]), t >= self.trajectory.duration_s
