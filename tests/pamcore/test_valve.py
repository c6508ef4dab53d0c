import math

import numpy as np
import pytest

from pamcore import layout as ix
from pamcore.params import ParameterError
from pamcore.valve import (
    ValveParams,
    area_fraction,
    choked_coefficient,
    command_for_fraction,
    command_for_mass_flow,
    critical_ratio,
    flow_coefficient,
    flows_through,
    orifice_mass_flow,
    subsonic_coefficient,
    valve_flows,
)

R, T, G = 287.05, 293.15, 1.4


def test_critical_ratio_and_choked_constant_match_the_reference_figures():
    assert critical_ratio(G) == pytest.approx(0.5283, abs=1e-4)
    assert choked_coefficient(G) == pytest.approx(0.4842, abs=1e-4)


def test_flow_is_continuous_at_the_critical_ratio():
    pcr = critical_ratio(G)
    assert subsonic_coefficient(pcr, G) == pytest.approx(choked_coefficient(G), rel=1e-12)
    below, above = flow_coefficient(pcr - 1e-9, G), flow_coefficient(pcr + 1e-9, G)
    assert abs(above - below) < 1e-6


def test_choked_branch_is_the_maximum_of_the_subsonic_function():
    # C1(r) peaks at the critical ratio: the choked constant is its maximum (corrected eq 1 and 2)
    ratios = np.linspace(0.0, 1.0, 2001)
    c1 = np.array([subsonic_coefficient(r, G) for r in ratios])
    assert ratios[np.argmax(c1)] == pytest.approx(critical_ratio(G), abs=1e-3)
    assert c1.max() == pytest.approx(choked_coefficient(G), rel=1e-5)


def test_flow_is_zero_at_equal_pressure_and_reverses_with_the_pressure_drop():
    assert orifice_mass_flow(1e-5, 4e5, 4e5, R, T, G) == 0.0
    forward = orifice_mass_flow(1e-5, 5e5, 4e5, R, T, G)
    assert forward > 0
    assert orifice_mass_flow(1e-5, 4e5, 5e5, R, T, G) == pytest.approx(-forward)


def test_flow_is_linear_in_area_and_in_pressure_at_a_fixed_ratio():
    base = orifice_mass_flow(1e-5, 5e5, 4e5, R, T, G)
    assert orifice_mass_flow(2e-5, 5e5, 4e5, R, T, G) == pytest.approx(2 * base, rel=1e-12)
    assert orifice_mass_flow(1e-5, 10e5, 8e5, R, T, G) == pytest.approx(2 * base, rel=1e-12)


@pytest.mark.parametrize("gamma", [1.4, 1.2, 1.67])
def test_the_plant_step_flow_is_eq1_from_the_raw_parameters(gamma):
    # flows_through reads sqrt(2/RT), the critical ratio, C2 and the gamma terms from the packed vector;
    # over choked and subsonic ratios, filling and venting, it is orifice_mass_flow to round-off
    p = np.zeros(ix.SIZE)
    ValveParams(gamma=gamma).pack_into(p)
    fill, vent = 2e-6, 3e-6
    for p_muscle in np.linspace(0.5e5, 9.5e5, 181):
        inflow, outflow = flows_through(fill, 0.0, p_muscle, p)
        expected = orifice_mass_flow(fill, p[ix.P_SUPPLY_ABS], p_muscle, R, T, gamma)
        assert inflow - outflow == pytest.approx(expected, rel=1e-13, abs=1e-18)
        inflow, outflow = flows_through(0.0, vent, p_muscle, p)
        expected = orifice_mass_flow(vent, p_muscle, p[ix.P_ATM], R, T, gamma)
        assert outflow - inflow == pytest.approx(expected, rel=1e-13, abs=1e-18)


def test_nominal_flow_of_the_valve_size():
    # docs/model.md §5: Cd*A_max = 11.63 mm^2 passes 700 standard l/min = 13.83 g/s at 6 bar g in, 5 bar g out
    atm = 101_325.0
    mdot = orifice_mass_flow(11.63e-6, 6e5 + atm, 5e5 + atm, R, T, G)
    assert mdot == pytest.approx(13.83e-3, rel=0.01)


def test_area_table_dead_band_and_breakpoints():
    p = np.zeros(ix.SIZE)
    ValveParams().pack_into(p)
    assert area_fraction(0.0, p) == 0.0
    assert area_fraction(0.1, p) == 0.0
    assert area_fraction(0.25, p) == pytest.approx(0.02)
    assert area_fraction(3.0, p) == pytest.approx(0.59)
    assert area_fraction(5.0, p) == 1.0
    assert area_fraction(7.0, p) == 1.0


def test_table_inverse_round_trips_and_never_lands_in_the_dead_band():
    p = np.zeros(ix.SIZE)
    ValveParams().pack_into(p)
    for u in np.linspace(0.11, 5.0, 97):
        assert command_for_fraction(area_fraction(u, p), p) == pytest.approx(u, abs=1e-9)
    assert command_for_fraction(1e-9, p) > 0.1
    assert command_for_fraction(0.0, p) == 0.0


@pytest.mark.parametrize("p_muscle_kpa", [50.0, 300.0, 600.0])
@pytest.mark.parametrize("mdot", [2e-4, 1e-3, -2e-4, -1e-3])
def test_eq14_inverts_eq1_through_the_table(model, p_muscle_kpa, mdot):
    p = model.pack()
    p_abs = p_muscle_kpa * 1e3 + p[ix.P_ATM]
    u = command_for_mass_flow(mdot, p_abs, p)
    inflow, outflow = valve_flows(u, p_abs, p)
    assert inflow - outflow == pytest.approx(mdot, rel=1e-9)


def test_valve_closed_at_centre_has_no_flow(model):
    assert valve_flows(0.0, 3e5, model.pack()) == (0.0, 0.0)
    assert valve_flows(0.05, 3e5, model.pack()) == (0.0, 0.0)


@pytest.mark.parametrize("field, value", [("gamma", math.nan), ("max_area_m2", math.inf), ("supply_gauge_pa", -1.0)])
def test_bad_parameters_are_refused(field, value):
    with pytest.raises(ParameterError) as err:
        ValveParams(**{field: value})
    assert err.value.field == field


def test_table_must_be_monotonic():
    with pytest.raises(ParameterError):
        ValveParams(table_fraction=(0.0, 0.5, 0.4, 1.0), table_u_v=(0.0, 1.0, 2.0, 5.0))
