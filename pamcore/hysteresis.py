"""Muscle hysteresis with memory: a Maxwell-slip model, i.e. a Prandtl-Ishlinskii operator of stop elements,
on the muscle's contraction (docs/model.md §2.4).

Its output h in [-1, 1] says which force branch the muscle is on: +1 the contraction branch (eq 4, after
shortening), -1 the extension branch (eq 7, after lengthening); the plant's extension weight is
(1 - h) / 2, the quantity the velocity blend (pamcore.plant.extension_weight) makes from the joint speed.
Element i of n is a spring in series with a slider that slips once the spring is stretched by r_i:
its normalised deflection z_i = E_{r_i}[x] / r_i stays in [-1, 1], with r_i = (travel / 2) i / n and
weight 1/n, so after a reversal from either branch h reaches the other one after `travel` metres of
contraction. The state (the memory) is the deflections, memory[i] of element i, all 0 in the virgin
state; it moves by the input's increments, exactly for any step (the input is taken as monotone between
samples), so the output depends on neither the rate nor the sampling, only on the path's reversal points.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MAX_ELEMENTS = 8
MEMORY_SIZE = MAX_ELEMENTS


def new_memory(branch: float = 0.0) -> np.ndarray:
    """Memory with every element at deflection `branch`: 0 the virgin state, where the force is the mean
    of the two branches as the velocity blend has it at rest; +1 / -1 fully on the contraction /
    extension branch."""
    return np.full(MEMORY_SIZE, float(branch))


@njit(cache=True, error_model="numpy")
def move(memory: np.ndarray, dx: float, elements: int, travel: float) -> None:
    """The elements after the input moved by dx [m] (the stop operator: each deflection moves with the
    input and is clipped at its element's slip, exactly, whatever the size of the step)."""
    if dx == 0.0:
        return
    # r_i = travel i / (2 n): dz_i = dx / r_i = dx (2 n / travel) / i
    scaled = dx * 2.0 * elements / travel
    for i in range(elements):
        z = memory[i] + scaled / (i + 1)
        memory[i] = 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)


@njit(cache=True, error_model="numpy")
def branch(memory: np.ndarray, elements: int) -> float:
    """h in [-1, 1]: +1 on the contraction branch, -1 on the extension branch."""
    total = 0.0
    for i in range(elements):
        total += memory[i]
    return total / elements


@njit(cache=True, error_model="numpy")
def extension_weight(memory: np.ndarray, elements: int) -> float:
    """The weight of eq 7 in the force (0 contraction branch, 1 extension branch), as the plant blends it."""
    return 0.5 * (1.0 - branch(memory, elements))


@njit(cache=True, error_model="numpy")
def trace(x: np.ndarray, x_before: float, memory: np.ndarray, elements: int, travel: float, out: np.ndarray) -> None:
    """out[k] = h after the input has moved on to x[k], from x_before and `memory` (left as at the end)."""
    last = x_before
    for k in range(x.shape[0]):
        move(memory, x[k] - last, elements, travel)
        last = x[k]
        out[k] = branch(memory, elements)


def lipschitz_bound(elements: int, travel: float) -> float:
    """Largest |dh/dx| [1/m] the operator can have (every element moving): the sum of 1 / (n r_i)."""
    return float(sum(2.0 / (travel * (i + 1)) for i in range(elements)))
