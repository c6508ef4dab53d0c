"""Oracle tests of the hysteresis operator with memory (pamcore/hysteresis.py, docs/model.md §2.4)."""

import itertools
import math

import numpy as np
import pytest

from pamcore import hysteresis as h
from pamcore import layout as ix
from pamcore.arm import joint_geometry
from pamcore.muscle import blended_force, force_terms
from pamcore.plant import default_plant
from pamcore.plant import extension_weight as blend_weight

TRAVEL = 4e-3  # m of contraction from one branch to the other


def _trace(x: np.ndarray, elements: int = 4, travel: float = TRAVEL, memory: np.ndarray | None = None) -> np.ndarray:
    """h along the input path x (from x[0]), from the virgin state or the memory given."""
    memory = h.new_memory() if memory is None else memory
    out = np.empty(x.size)
    h.trace(np.asarray(x, dtype=float), float(x[0]), memory, elements, travel, out)
    return out


def _path(extrema: list[float], step: float = 2e-5) -> np.ndarray:
    """Piecewise-linear input through the given turning points, sampled at most `step` apart, each
    turning point itself a sample."""
    pieces = [np.array([extrema[0]])]
    for a, b in itertools.pairwise(extrema):
        n = max(int(math.ceil(abs(b - a) / step)), 1)
        pieces.append(np.linspace(a, b, n + 1)[1:])
    return np.concatenate(pieces)


@pytest.mark.parametrize("elements", [1, 4, 8])
def test_a_periodic_input_closes_its_loop_after_the_first_period(elements):
    # one period with a minor loop inside the major one (0 -> 6 -> 4.5 -> 5.5 -> 1 -> 0 mm)
    period = _path([0.0, 6e-3, 4.5e-3, 5.5e-3, 1e-3, 0.0])[1:]
    x = np.concatenate([[0.0], np.tile(period, 4)])
    out = _trace(x, elements)
    n = period.size
    second, third, fourth = out[1 + n : 1 + 2 * n], out[1 + 2 * n : 1 + 3 * n], out[1 + 3 * n :]
    assert np.array_equal(second, third) and np.array_equal(third, fourth)
    assert np.ptp(second) > 1.0  # it did go round a loop, not sit still


@pytest.mark.parametrize("elements", [1, 4, 8])
def test_a_minor_loop_returns_to_the_state_it_left(elements):
    # return-point memory: down to 3 mm, a minor loop up to 4 mm and back, and the state at 3 mm is as
    # before the loop, element by element
    memory = h.new_memory()
    _trace(_path([0.0, 8e-3, 3e-3]), elements, memory=memory)
    before = memory.copy()
    _trace(_path([3e-3, 4e-3, 3.2e-3, 3.9e-3, 3e-3]), elements, memory=memory)
    assert memory == pytest.approx(before, abs=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_a_larger_excursion_wipes_out_the_smaller_ones(seed):
    # wiggles inside [x0, M] leave no trace once the input reaches M: the state equals that of a direct
    # move x0 -> M, from the same (non-virgin) start, upwards and downwards
    rng = np.random.default_rng(seed)
    x0, top = 2e-3, 2e-3 + rng.uniform(1e-3, 8e-3)
    for sign in (1.0, -1.0):
        start = h.new_memory()
        _trace(_path([x0, x0 - sign * 1.5e-3, x0]), memory=start)  # some history first
        wiggles = x0 + sign * rng.uniform(0.0, 1.0, 12) * (top - x0)
        end = x0 + sign * (top - x0)
        direct, winding = start.copy(), start.copy()
        _trace(_path([x0, end]), memory=direct)
        _trace(_path([x0, *wiggles, end]), memory=winding)
        assert winding == pytest.approx(direct, abs=1e-12)


def test_an_excursion_past_the_travel_erases_all_memory():
    for history in ([0.0, 3e-3, 1e-3, 2.5e-3], [0.0, -2e-3, 1e-3], [0.0]):
        memory = h.new_memory()
        _trace(_path([*history, 20e-3]), memory=memory)
        assert memory[:4] == pytest.approx(np.ones(4))  # the 4 elements in use
        _trace(_path([20e-3, 20e-3 - TRAVEL]), memory=memory)
        assert h.branch(memory, 4) == pytest.approx(-1.0, abs=1e-12)


def test_the_same_path_at_two_speeds_gives_the_same_output():
    # x = A sin(2 pi t / T) sampled at 1 ms for T = 1 s and T = 4 s (peaks on samples): at the shared
    # points of the path the outputs agree, and the slow run's extra samples change nothing
    dt, amplitude = 1e-3, 5e-3
    fast_t = np.arange(0, 3.0, dt)
    slow_t = np.arange(0, 12.0, dt)
    fast = _trace(amplitude * np.sin(2 * np.pi * fast_t / 1.0))
    slow = _trace(amplitude * np.sin(2 * np.pi * slow_t / 4.0))
    assert np.max(np.abs(slow[::4] - fast)) < 1e-12
    # the velocity blend is not rate independent: the same path gives different weights
    p = default_plant().pack()
    rate = np.array([blend_weight(w, p) for w in (2 * np.pi * amplitude * np.cos(2 * np.pi * fast_t[:200]))])
    slower = np.array(
        [blend_weight(w, p) for w in (2 * np.pi * amplitude / 4 * np.cos(2 * np.pi * slow_t[:800:4] / 4))]
    )
    assert np.max(np.abs(rate - slower)) > 0.01


def test_the_velocity_blend_is_the_limit_of_one_element_with_vanishing_travel():
    # a joint swinging 20-60 deg; the blend's weight from the speed, one element's from the contraction.
    # As travel and blend width go to zero they agree wherever the joint moves; at the turning points
    # (at rest) the blend is half and half, the element keeps the branch it came on
    p = default_plant().pack()
    t = np.arange(0, 4.0, 1e-3)
    theta = np.radians(40 + 20 * np.sin(2 * np.pi * t / 2.0))
    omega = np.radians(20 * np.pi * np.cos(2 * np.pi * t / 2.0))
    dl = np.array([joint_geometry(th, p)[0] for th in theta])
    moving = np.abs(omega) > 0.05
    gaps = []
    for travel, width in ((1e-3, 1e-2), (1e-5, 1e-3), (1e-8, 1e-4)):
        q = p.copy()
        q[ix.INV_HYSTERESIS_RATE] = 1.0 / width
        memory = h.new_memory(1.0)  # it starts contracting, at full speed
        weight = np.empty(t.size)
        for k in range(t.size):
            h.move(memory, dl[k] - dl[k - 1] if k else 0.0, 1, travel)
            weight[k] = h.extension_weight(memory, 1)
        blend = np.array([blend_weight(w, q) for w in omega])
        gaps.append(np.max(np.abs(weight[moving] - blend[moving])))
    assert gaps[0] > 0.1 and gaps[-1] < 1e-12
    top = np.argmin(np.abs(t - 0.5))  # omega = 0 at the top of the swing, reached while contracting
    assert blend_weight(0.0, p) == 0.5 and weight[top] == 0.0


@pytest.mark.parametrize("seed", range(6))
def test_no_cycle_creates_energy(seed):
    # the operator's loop integral over any closed cycle is >= 0, and so is the muscle's dissipated work
    # -loop F d(dl) at constant pressure (the force follows the branch weight)
    rng = np.random.default_rng(seed)
    extrema = list(np.cumsum(rng.uniform(-6e-3, 6e-3, 9)) % 0.05 + 0.005)
    period = _path([*extrema, extrema[0]], step=1e-6)
    x = np.concatenate([period, period[1:]])
    out = _trace(x)
    n = period.size
    xs, hs = x[n - 1 :], out[n - 1 :]  # the second period, after the transient
    loop = np.sum(0.5 * (hs[1:] + hs[:-1]) * np.diff(xs))
    assert loop >= -1e-9
    p = default_plant().pack()
    force = np.empty(xs.size)
    for k in range(xs.size):
        ideal, bracket, elastic = force_terms(xs[k], p)
        force[k] = blended_force(300e3, ideal, bracket, elastic, 0.5 * (1.0 - hs[k]), p)
    work = -np.sum(0.5 * (force[1:] + force[:-1]) * np.diff(xs))
    assert work >= -1e-6


@pytest.mark.parametrize("elements", [1, 3, 8])
def test_the_major_loop_has_the_area_of_its_parallelograms(elements):
    # each element's loop over a span L >= 2 r_i is a parallelogram of area 2 (L - 2 r_i); the sum with
    # weights 1/n is 2L - travel (n + 1) / n
    span = 12e-3
    x = _path([0.0, span, 0.0, span, 0.0], step=1e-7)
    out = _trace(x, elements)
    half = x.size // 2  # x = 0 after the first cycle, every element on the extension branch
    xs, hs = x[half:], out[half:]
    loop = np.sum(0.5 * (hs[1:] + hs[:-1]) * np.diff(xs))
    assert loop == pytest.approx(2 * span - TRAVEL * (elements + 1) / elements, rel=1e-4)


def test_the_output_is_continuous_in_the_input():
    rng = np.random.default_rng(3)
    x = np.cumsum(rng.normal(0.0, 5e-5, 20000))
    out = _trace(x)
    bound = h.lipschitz_bound(4, TRAVEL)
    assert np.all(np.abs(np.diff(out)) <= bound * np.abs(np.diff(x)) + 1e-12)
    assert np.all(np.abs(out) <= 1.0)
    # no jump at a reversal: a 1-um step back moves the output by at most the bound times 1 um
    memory = h.new_memory()
    _trace(_path([0.0, 10e-3]), memory=memory)
    before = h.branch(memory, 4)
    h.move(memory, -1e-6, 4, TRAVEL)
    assert abs(h.branch(memory, 4) - before) <= bound * 1e-6 + 1e-12
