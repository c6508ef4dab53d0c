import re

import numpy as np
import pytest
from numba import njit
from numba.core.errors import TypingError

from pamcore.controllers import kernel as k
from pamcore.controllers import make_controller
from pamcore.plant import default_plant, rk4_step
from pamcore.pointer import data_pointer


@njit
def _read_then_write(a: np.ndarray, i: int, value: float) -> float:
    p = data_pointer(a)
    before = p[i]
    p[i] = value
    return before


def test_a_borrowed_pointer_reads_and_writes_the_arrays_own_memory():
    a = np.arange(5.0)
    assert _read_then_write(a, 3, -7.5) == 3.0
    np.testing.assert_array_equal(a, [0.0, 1.0, 2.0, -7.5, 4.0])


def test_only_a_contiguous_vector_gives_a_pointer():
    with pytest.raises(TypingError):
        _read_then_write(np.zeros((2, 2)), 0, 1.0)
    with pytest.raises(TypingError):
        _read_then_write(np.zeros(6)[::2], 0, 1.0)


def _reference_counts(ir: str) -> int:
    """NRT increments and decrements in the compiled function's own body (not its Python wrapper)."""
    start = next(m.end() for m in re.finditer(r"^define [^\n]*@_ZN\S*3run", ir, re.M))
    body = ir[start : ir.index("\n}\n", start)]
    return body.count("@NRT_incref(") + body.count("@NRT_decref(")


def test_the_plant_step_and_the_controller_tick_count_no_references():
    # compiled here without the cache (inspection needs fresh code): steps through a loop like the
    # batch's. Its own arrays are counted on entry and exit; before the borrowed pointers, each tick's
    # inlined stages and controller counted the parameter vectors again (38 counts in this loop)
    @njit
    def run(p: np.ndarray, g: np.ndarray, model: np.ndarray, ticks: int) -> float:
        s = np.zeros(k.S_SIZE)
        terms = np.zeros(k.T_SIZE)
        theta, omega, pressure = 0.3, 0.0, 4.0e5
        for _ in range(ticks):
            u = k.update(k.FUZZY, g, s, model, 1e-3, 0.5, 0.0, 0.0, theta, pressure - 1e5, 23.0, terms)
            theta, omega, pressure = rk4_step(theta, omega, pressure, u, 23.0, 1e-3, p)
        return theta

    fuzzy = make_controller("fuzzy")
    assert np.isfinite(run(default_plant().pack(), fuzzy.gain_vector.copy(), fuzzy.model_vector.copy(), 400))
    assert _reference_counts(run.inspect_llvm(run.signatures[0])) <= 8
