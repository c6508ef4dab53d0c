"""Eq 3, written once: the rate of the absolute pressure of the air in the muscles (docs/model.md §3).

    dP/dt = (R T / V) (alpha_in m_in - alpha_out m_out) - alpha P (dV/dt) / V

The plant's right-hand side (pamcore.plant) and the fill time of pamcore.statics both take it from here.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from pamcore import layout as ix


@njit(cache=True, error_model="numpy", inline="always")
def pressure_rate(
    pressure: float, inflow: float, outflow: float, inv_volume: float, volume_rate: float, p: np.ndarray
) -> float:
    """dP/dt [Pa/s] at absolute pressure [Pa] with the valve's mass flows in and out [kg/s], 1 / the air
    volume [1/m^3] and the volume's rate [m^3/s]."""
    rt = p[ix.GAS_R] * p[ix.TEMPERATURE]
    return (
        rt * inv_volume * (p[ix.ALPHA_IN] * inflow - p[ix.ALPHA_OUT] * outflow)
        - p[ix.ALPHA_VOLUME] * pressure * volume_rate * inv_volume
    )
