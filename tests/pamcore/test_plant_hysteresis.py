"""The plant with hysteresis memory (pamcore.plant.memory_step, the `hysteretic` preset, docs/model.md §2.4)."""

import dataclasses
import itertools
import math

import numpy as np
import pytest

from pamcore import closed_loop as cl
from pamcore import hysteresis as h
from pamcore import layout as ix
from pamcore.arm import joint_geometry, total_inertia
from pamcore.controllers import make_controller
from pamcore.muscle import muscle_state
from pamcore.params import ParameterError
from pamcore.plant import (
    PLANT_PRESETS,
    default_plant,
    group_torque,
    hysteretic_plant,
    memory_extension_weight,
    memory_step,
    plant_preset,
    rk4_step,
)
from pamcore.plant_file import overrides_of, plant_with_overrides
from pamcore.rig import STATE_SIZE, SimulatedRig
from pamcore.sim import initial_state, simulate
from pamcore.statics import hold_pressure
from pamcore.trajectory import lift_hold_return


def _path_memory(angles_deg: list[float]) -> np.ndarray:
    """The hysteretic preset's memory of an arm moved through these angles (the contraction along the way)."""
    plant = hysteretic_plant()
    p = plant.pack()
    memory = h.new_memory()
    dl = [joint_geometry(math.radians(a), p)[0] for a in angles_deg]
    for a, b in itertools.pairwise(dl):
        h.move(memory, b - a, plant.hysteresis_elements, plant.hysteresis_travel_m)
    return memory


def test_without_memory_the_step_is_rk4_step_bit_for_bit():
    rng = np.random.default_rng(0)
    for name in ("paper-sim", "rig-like"):
        p = plant_preset(name).pack()
        for _ in range(200):
            theta, omega = rng.uniform(0.1, 1.7), rng.uniform(-2.0, 2.0)
            pressure, u, m = rng.uniform(1.2e5, 9e5), rng.uniform(-5, 5), rng.uniform(0, 45)
            memory = rng.uniform(-1, 1, h.MEMORY_SIZE)
            kept = memory.copy()
            assert memory_step(theta, omega, pressure, u, m, 1e-3, p, memory) == rk4_step(
                theta, omega, pressure, u, m, 1e-3, p
            )
            assert np.array_equal(memory, kept)


def test_the_hysteretic_preset_is_paper_sim_with_memory():
    assert sorted(PLANT_PRESETS) == ["hysteretic", "paper-sim", "rig-like"]
    plant = plant_preset("hysteretic")
    assert plant.has_memory and not default_plant().has_memory
    assert overrides_of(plant, default_plant()) == {"hysteresis_travel_m": 0.004}
    # a plant file turns it on (or off) on any preset, with the field and the reason for bad values
    on = plant_with_overrides(default_plant(), {"hysteresis_travel_m": 0.004, "hysteresis_elements": 4})
    assert on == plant
    for bad, field in (
        ({"hysteresis_elements": 2.5}, "hysteresis_elements"),
        ({"hysteresis_elements": 9}, "hysteresis_elements"),
        ({"hysteresis_travel_m": -1e-3}, "hysteresis_travel_m"),
        ({"hysteresis_travel_m": 1e-8}, "hysteresis_travel_m"),
        ({"hysteresis_travel_m": math.nan}, "hysteresis_travel_m"),
    ):
        with pytest.raises(ParameterError) as err:
            plant_with_overrides(default_plant(), bad)
        assert err.value.field == field
    with pytest.raises(ParameterError, match="whole number"):
        dataclasses.replace(default_plant(), hysteresis_elements=3.0)


def test_at_rest_the_force_depends_on_the_branch_the_muscle_came_on():
    # the same state (60 deg, at rest, the pressure that holds 23 kg with the branches' mean) reached by
    # a lift from 40 deg or a lowering from 80 deg: with memory the arm sags after the lift (eq 4, the
    # weaker branch) and rises after the lowering (eq 7); the blend has one force at rest, whatever came
    x0 = initial_state(default_plant(), math.radians(60), 23.0)
    for plant, expect in ((hysteretic_plant(), (0.0, 1.0)), (default_plant(), (0.5, 0.5))):
        p = plant.pack()
        lifted, lowered = _path_memory([40.0, 50.0, 60.0]), _path_memory([80.0, 70.0, 60.0])
        weights = (memory_extension_weight(0.0, p, lifted), memory_extension_weight(0.0, p, lowered))
        assert weights == pytest.approx(expect, abs=1e-12)
        after_lift = memory_step(x0[0], 0.0, x0[2], 0.0, 23.0, 1e-3, p, lifted)[1]
        after_lowering = memory_step(x0[0], 0.0, x0[2], 0.0, 23.0, 1e-3, p, lowered)[1]
        if plant.has_memory:
            # the acceleration of half the band between the branches (5.9 N m at 60 deg, 23 kg; the
            # friction the first millisecond's speed meets takes a few per cent off it)
            dl, arm = joint_geometry(x0[0], p)
            ideal, bracket, elastic, _, _ = muscle_state(dl, p)
            band = [group_torque(x0[2] - p[ix.P_ATM], w, arm, ideal, bracket, elastic, p) for w in (0.0, 0.5, 1.0)]
            inertia = total_inertia(23.0, p)
            assert band[1] - band[0] > 5.0
            assert after_lift / 1e-3 == pytest.approx((band[0] - band[1]) / inertia, rel=0.05)
            assert after_lowering / 1e-3 == pytest.approx((band[2] - band[1]) / inertia, rel=0.05)
        else:
            assert after_lift == after_lowering and abs(after_lift) < 1e-9


def _hold_after_disturbances(plant_name: str) -> list[float]:
    """The closed-valve arm at 60 deg with 23 kg, 7 kg put on and taken off, then taken off and put back:
    the angle [deg] it rests at after each, and at the start."""
    plant = plant_preset(plant_name)
    p = plant.pack()
    x = initial_state(plant, math.radians(60), 23.0)  # the memory in the state, virgin
    angles = []
    for payload, seconds in ((23.0, 2.0), (30.0, 4.0), (23.0, 6.0), (16.0, 4.0), (23.0, 6.0)):
        for _ in range(int(round(seconds / 1e-3))):
            cl.plant_step(x, 0.0, payload, 1e-3, p)
        angles.append(math.degrees(x[cl.X_THETA]))
    return angles[0::2]


def test_the_arm_holds_an_offset_after_a_disturbance_that_the_blend_does_not():
    # valve shut, so the air in the muscles is fixed: after a payload is added and removed the blend's arm
    # comes back to where it was; the arm with memory stays lower (it came back contracting, on the weaker
    # branch), after one removed and put back it stays higher. Measured: -0.78 and +0.57 deg on
    # hysteretic, -0.04 and -0.03 deg on paper-sim (the Coulomb friction's slow creep)
    start, after_heavier, after_lighter = _hold_after_disturbances("hysteretic")
    assert start == pytest.approx(60.0, abs=1e-9)
    assert after_heavier - start < -0.5 and after_lighter - start > 0.4
    blend_start, blend_heavier, blend_lighter = _hold_after_disturbances("paper-sim")
    assert abs(blend_heavier - blend_start) < 0.1 and abs(blend_lighter - blend_start) < 0.1


def test_in_closed_loop_the_arm_at_rest_after_a_lift_holds_on_the_contraction_branch():
    # fuzzy (no integrator: once inside the valve's dead band the air is shut in) lifts 23 kg to 80 deg
    # and rests there: on hysteretic the pressure that holds it is eq 4's at its angle (the muscle came
    # up shortening), 14 kPa above the branches' mean that paper-sim holds it with
    trajectory = lift_hold_return(hold_s=10.0)
    for plant, branch in ((hysteretic_plant(), 0.0), (default_plant(), 0.5)):
        run = simulate(make_controller("fuzzy"), trajectory, 23.0, plant=plant)
        rest = (run.t > 18.0) & (run.t < 20.0)  # the last 2 s of the hold
        assert np.max(np.abs(run.omega[rest])) < 3e-3  # at rest: under 0.2 deg/s
        theta, pressure = float(np.mean(run.theta[rest])), float(np.mean(run.pressure_gauge[rest]))
        on_branch = hold_pressure(plant, theta, 23.0, extending=branch)
        mean = hold_pressure(plant, theta, 23.0, extending=0.5)
        if plant.has_memory:
            assert pressure == pytest.approx(on_branch, abs=1e3) and pressure - mean > 10e3
        else:
            assert pressure == pytest.approx(mean, abs=3e3)


def test_the_rig_carries_the_memory_as_the_simulator_does():
    # the stepwise rig (the emulator's and the simulated driver's) on hysteretic: the simulator's run
    # exactly, without noise, and a rig restored from a stored state mid-run goes on with the same memory
    quiet = dataclasses.replace(hysteretic_plant(), angle_noise_deg=0.0, angle_quantum_deg=0.0, pressure_noise_pa=0.0)
    trajectory = lift_hold_return(rest_s=0.5, lift_s=2.0, hold_s=1.0, return_s=2.0, final_rest_s=0.5)
    batch = simulate(make_controller("ff+pid"), trajectory, 23.0, plant=quiet)
    rig = SimulatedRig(quiet, theta=trajectory.start_rad, payload_kg=23.0, dt=1e-3)
    assert np.array_equal(rig.state, initial_state(quiet, trajectory.start_rad, 23.0))
    for k, u in enumerate(batch.u):
        assert rig.theta == batch.theta[k]
        rig.apply(float(u))
    for _ in range(20):
        rig.apply(0.0)  # the delay line, which is not stored, holds only zeros now
    stored = np.empty(STATE_SIZE)
    rig.store(stored)
    assert np.max(np.abs(stored[cl.X_MEMORY : cl.X_SIZE])) > 0.5  # the memory is in the stored state
    twin = SimulatedRig(quiet, theta=0.3, payload_kg=0.0, dt=1e-3)
    twin.restore(stored)
    for k in range(1500):
        u = 0.8 * math.sin(k / 60)  # fill and vent: the arm reverses, the memory matters
        rig.apply(u)
        twin.apply(u)
    assert np.array_equal(twin.state, rig.state)
