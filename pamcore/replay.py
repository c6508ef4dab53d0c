"""Open-loop replay: a recorded valve command through the plant, with the simulator's own step.

The closed loop (pamcore.closed_loop.tick) puts each tick's command into the valve's transport delay and
steps the plant with closed_loop.plant_step; here the command comes from a record instead of a controller. The
delay may be a fraction of a tick, so that identification (pamcore.identify) can move it smoothly: the
command reaching the orifice is then the linear blend of the two recorded commands either side. At a
whole number of ticks the replay is the simulator's plant path exactly.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pamcore import closed_loop as cl
from pamcore import layout as ix


# nogil: the web process replays runs on threads (a run's twin, the run list's residuals, 100 and more replays
# each), which must leave its event loop and the e-stop's path running
@njit(cache=True, nogil=True, error_model="numpy")
def replay(
    plant: np.ndarray,
    u: np.ndarray,
    payload_kg: np.ndarray,
    x0: np.ndarray,
    delay_ticks: float,
    dt: float,
    theta_out: np.ndarray,
    pressure_gauge_out: np.ndarray,
) -> None:
    """True angle [rad] and gauge pressure [Pa] at each tick (before that tick's step), from plant state
    x0 (pamcore.closed_loop.X_*); before the record the valve is at its closed centre (0 V)."""
    n = u.shape[0]
    whole = int(np.floor(delay_ticks))
    frac = delay_ticks - whole
    x = x0.copy()
    p_atm = plant[ix.P_ATM]
    for i in range(n):
        theta_out[i] = x[cl.X_THETA]
        pressure_gauge_out[i] = x[cl.X_PRESSURE] - p_atm
        j = i - whole
        near = u[j] if j >= 0 else 0.0
        if frac > 0.0:
            far = u[j - 1] if j >= 1 else 0.0
            u_valve = (1.0 - frac) * near + frac * far
        else:
            u_valve = near
        cl.plant_step(x, u_valve, payload_kg[i], dt, plant)
