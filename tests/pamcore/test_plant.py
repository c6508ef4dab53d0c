import dataclasses
import math

import numpy as np
import pytest

from pamcore import layout as ix
from pamcore.arm import joint_geometry
from pamcore.muscle import air_volume
from pamcore.plant import Plant, PlantState, derivative, effective_pressure, extension_weight, rk4_step
from pamcore.sim import initial_state
from pamcore.valve import valve_flows


def test_equilibrium_state_does_not_move(plant):
    p = Plant(plant)
    x0 = initial_state(plant, math.radians(60), 23.0)
    _, alpha, dp = p.derivative(PlantState(*x0[:3]), 0.0, 23.0)
    assert abs(alpha) < 1e-6
    assert dp == 0.0


def test_closed_valve_conserves_the_polytropic_invariant_while_the_arm_swings(plant):
    # With the valve closed no air crosses the boundary; eq 3 then reduces to dP/P = -alpha dV/V, so
    # P V^alpha stays constant (the air mass at the polytropic temperature is conserved).
    p = Plant(plant)
    x0 = initial_state(plant, math.radians(40), 11.0)
    state = PlantState(x0[0], 0.0, x0[2] + 60e3)  # over-pressure: the arm rises and oscillates
    packed = p.packed

    def invariant(s: PlantState) -> float:
        return s.pressure_abs * air_volume(joint_geometry(s.theta, packed)[0], packed) ** plant.alpha_volume

    start = invariant(state)
    angles = []
    for _ in range(3000):
        state = p.step(state, 0.0, 11.0, 1e-3)
        angles.append(state.theta)
    assert np.ptp(np.degrees(angles)) > 5.0  # it did move
    assert invariant(state) == pytest.approx(start, rel=1e-8)


def test_air_mass_balance_while_venting(model):
    # With isothermal exponents (alpha = alpha_out = 1) eq 3 is exactly d(PV/RT)/dt = -mdot_out: the air
    # mass in the muscles must fall by the integrated vent flow, however the arm moves meanwhile.
    iso = dataclasses.replace(model, alpha_volume=1.0, alpha_out=1.0)
    p = Plant(iso)
    packed = p.packed
    rt = model.valve.gas_constant * model.valve.temperature_k
    x0 = initial_state(iso, math.radians(50), 11.0)
    state = PlantState(*x0[:3])

    def mass(s: PlantState) -> float:
        return s.pressure_abs * air_volume(joint_geometry(s.theta, packed)[0], packed) / rt

    mass0 = mass(state)
    vented = 0.0
    dt = 1e-4
    for _ in range(10000):
        before = state
        state = p.step(state, -1.5, 11.0, dt)
        vented += (
            0.5
            * dt
            * (valve_flows(-1.5, before.pressure_abs, packed)[1] + valve_flows(-1.5, state.pressure_abs, packed)[1])
        )
    assert math.degrees(x0[0] - state.theta) > 10.0  # the arm came down meanwhile
    assert mass0 - mass(state) == pytest.approx(vented, rel=1e-5)


def test_low_pressure_deficit_is_continuous_and_ends_near_57_kpa(plant):
    p = plant.pack()
    threshold = plant.low_pressure_threshold_pa
    assert effective_pressure(threshold - 1e-3, p) == pytest.approx(threshold, abs=1e-2)
    assert effective_pressure(threshold + 1.0, p) == threshold + 1.0
    pressures = np.linspace(0, 100e3, 10001)
    zero = pressures[np.argmin([abs(effective_pressure(x, p)) for x in pressures])]
    assert zero == pytest.approx(57e3, abs=1.5e3)


def test_model_has_no_deficit_and_the_plant_is_weaker(model, plant):
    assert effective_pressure(50e3, model.pack()) == 50e3
    assert plant.pack()[ix.FORCE_SCALE] == 0.95
    assert plant.pack()[ix.I_Z] == pytest.approx(model.pack()[ix.I_Z] * 1.05)
    assert plant.pack()[ix.VISCOUS_B] == pytest.approx(22.0)


def test_leak_fraction_bleeds_a_closed_valve(model):
    leaky = dataclasses.replace(model, valve=dataclasses.replace(model.valve, leak_fraction=0.005))
    inflow, outflow = valve_flows(0.0, 3e5, leaky.pack())
    assert inflow > 0 and outflow > 0


@pytest.mark.parametrize("name", ["paper-sim", "rig-like"])
def test_inverse_of_the_low_pressure_deficit_matches_a_root_finder(name):
    from scipy.optimize import brentq

    from pamcore.plant import plant_preset, pressure_for_effective

    p = plant_preset(name).pack()
    for target in (-20e3, 0.0, 30e3, 120e3, 0.27e6, 0.4e6):
        expected = brentq(lambda x, y=target: effective_pressure(x, p) - y, -1e5, 1e6, xtol=1e-6)
        assert pressure_for_effective(target, p) == pytest.approx(expected, abs=1e-3)


def test_presets_differ_only_in_the_low_pressure_deficit():
    from pamcore.plant import PLANT_PRESETS, plant_preset

    # the third, hysteretic, differs in its hysteresis (tests/pamcore/test_plant_hysteresis.py)
    assert sorted(PLANT_PRESETS) == ["hysteretic", "paper-sim", "rig-like"]
    paper, rig = plant_preset("paper-sim"), plant_preset("rig-like")
    assert paper.low_pressure_deficit_pa == 90e3 and rig.low_pressure_deficit_pa == 150e3
    assert dataclasses.replace(rig, low_pressure_deficit_pa=90e3) == paper
    # the rig-like muscle pulls nothing below 77.4 kPa (paper-sim: 57 kPa), the root of P = p_lo (1 - P/T)^2
    p = rig.pack()
    pressures = np.linspace(0, 150e3, 15001)
    zero = pressures[np.argmin([abs(effective_pressure(x, p)) for x in pressures])]
    assert zero == pytest.approx(77.43e3, abs=0.1e3)
    with pytest.raises(KeyError, match="rig-like"):
        plant_preset("rig")


def test_the_blend_weight_is_half_of_one_minus_tanh(plant):
    p = plant.pack()
    rate = plant.hysteresis_rate_rad_s
    for omega in np.linspace(-2.0, 2.0, 801):
        assert extension_weight(omega, p) == pytest.approx(0.5 * (1.0 - math.tanh(omega / rate)), abs=3e-16)
    assert extension_weight(1e6, p) == 0.0 and extension_weight(-1e6, p) == 1.0


def test_the_compiled_step_is_textbook_rk4_on_the_right_hand_side(plant):
    # The step hoists the valve, the inertia and the crank's sincos out of its stages; a plain RK4 over
    # derivative() (libm at every stage) must give the same trajectory to round-off.
    p = plant.pack()
    dt, payload = 1e-3, 23.0
    a = b = tuple(initial_state(plant, math.radians(20.0), payload)[:3])
    for i in range(3000):
        u = 1.2 * math.sin(i * 2e-3) + 0.3  # fills and vents, the arm swings through 20-60 deg
        a = rk4_step(*a, u, payload, dt, p)
        k1 = derivative(*b, u, payload, p)
        k2 = derivative(*(x + 0.5 * dt * k for x, k in zip(b, k1, strict=True)), u, payload, p)
        k3 = derivative(*(x + 0.5 * dt * k for x, k in zip(b, k2, strict=True)), u, payload, p)
        k4 = derivative(*(x + dt * k for x, k in zip(b, k3, strict=True)), u, payload, p)
        b = tuple(x + dt / 6.0 * (q + 2 * r + 2 * s + t) for x, q, r, s, t in zip(b, k1, k2, k3, k4, strict=True))
    assert abs(math.degrees(a[0] - math.radians(20.0))) > 5.0  # it moved
    assert a[0] == pytest.approx(b[0], rel=1e-11)
    assert a[1] == pytest.approx(b[1], rel=1e-9, abs=1e-12)
    assert a[2] == pytest.approx(b[2], rel=1e-11)
