import dataclasses
import math

import numpy as np
import pytest

from pamcore import layout as ix
from pamcore.arm import joint_geometry
from pamcore.muscle import (
    MuscleParams,
    air_volume,
    air_volume_per_length,
    branch_force,
    muscle_force,
    pressure_for_force,
    shape,
)
from pamcore.plant import PlantParams


def packed(model):
    return model.pack()


def test_derived_geometry_matches_the_reference_figures():
    m = MuscleParams()
    assert m.braid_length_m == pytest.approx(0.4414, abs=1e-4)
    assert m.turns == pytest.approx(2.337, abs=1e-3)
    assert m.bladder_volume_m3 == pytest.approx(47.85e-6, rel=1e-3)


def test_braid_length_and_bladder_volume_are_conserved(model):
    p = packed(model)
    for dl in np.linspace(0.0, 0.07, 15):
        length, radius, thickness = shape(dl, p)
        assert length**2 + (2 * math.pi * p[ix.TURNS_N] * radius) ** 2 == pytest.approx(p[ix.BRAID_B] ** 2)
        assert math.pi * (radius**2 - (radius - thickness) ** 2) * length == pytest.approx(p[ix.V_BLADDER])
    length, radius, thickness = shape(0.0, p)
    assert (radius, thickness) == pytest.approx((0.0127, 0.0016))


@pytest.mark.parametrize(
    "angle, radius_mm, thickness_mm", [(45, 15.77, 1.343), (90, 19.25, 1.205), (100, 19.93, 1.193)]
)
def test_radius_and_thickness_figures(model, angle, radius_mm, thickness_mm):
    p = packed(model)
    dl, _ = joint_geometry(math.radians(angle), p)
    _, radius, thickness = shape(dl, p)
    assert radius * 1e3 == pytest.approx(radius_mm, abs=0.01)
    assert thickness * 1e3 == pytest.approx(thickness_mm, abs=0.002)


def test_force_range_at_supply(model):
    p = packed(model)
    angles = np.radians(np.linspace(0, 100, 101))
    forces = [muscle_force(0.83e6, joint_geometry(a, p)[0], 0.0, p) for a in angles]
    assert min(forces) == pytest.approx(1348, rel=0.01)
    assert max(forces) == pytest.approx(3060, rel=0.01)


def test_elastic_terms_make_force_negative_below_a_threshold_at_max_contraction(model):
    p = packed(model)
    dl = joint_geometry(math.radians(100), p)[0]
    threshold = pressure_for_force(0.0, dl, 0.0, p)
    assert threshold == pytest.approx(114.6e3, rel=0.01)
    assert branch_force(threshold - 1e3, dl, 0.0, p) < 0
    assert muscle_force(threshold - 1e3, dl, 0.0, p) == 0.0  # slack tendon


def test_extension_branch_is_5_to_9_percent_stronger(model):
    p = packed(model)
    ratios = []
    for a in np.radians(np.linspace(1, 100, 100)):
        dl = joint_geometry(a, p)[0]
        ratios.append(muscle_force(0.83e6, dl, 1.0, p) / muscle_force(0.83e6, dl, 0.0, p))
    assert min(ratios) == pytest.approx(1.052, abs=0.002)
    assert max(ratios) == pytest.approx(1.089, abs=0.002)


@pytest.mark.parametrize("extending", [0.0, 1.0])
def test_eq12_inverts_eq4_and_eq7(model, extending):
    p = packed(model)
    for dl in np.linspace(0.0, 0.069, 10):
        for pressure in (0.15e6, 0.4e6, 0.8e6):
            force = branch_force(pressure, dl, extending, p)
            assert pressure_for_force(force, dl, extending, p) == pytest.approx(pressure, rel=1e-10)


def test_force_scales_with_the_square_of_size():
    # dimensional check of the corrected thickness term: scale every length by k at fixed angle and
    # pressure, and every term of eq 4-6 must scale by k^2 (a printed P t L / (2 pi R^2 N^2) would not)
    base = PlantParams()
    k = 1.7
    m = base.muscle
    scaled = dataclasses.replace(
        base,
        muscle=dataclasses.replace(
            m,
            rest_length_m=m.rest_length_m * k,
            rest_radius_m=m.rest_radius_m * k,
            rest_thickness_m=m.rest_thickness_m * k,
        ),
    )
    p1, p2 = base.pack(), scaled.pack()
    for frac in (0.0, 0.05, 0.15):
        f1 = branch_force(0.5e6, frac * m.rest_length_m, 0.0, p1)
        f2 = branch_force(0.5e6, frac * m.rest_length_m * k, 0.0, p2)
        assert f2 == pytest.approx(k**2 * f1, rel=1e-10)


def test_air_volume_figures_and_derivative(model):
    p = packed(model)
    assert air_volume(0.0, p) == pytest.approx(0.719e-3, rel=2e-3)
    assert air_volume(joint_geometry(math.radians(100), p)[0], p) == pytest.approx(1.557e-3, rel=2e-3)
    for dl in (0.0, 0.03, 0.06):
        h = 1e-7
        # dV/dL with L = L0 - dl, by central difference
        numeric = -(air_volume(dl + h, p) - air_volume(dl - h, p)) / (2 * h)
        assert air_volume_per_length(dl, p) == pytest.approx(numeric, rel=1e-6)


@pytest.mark.parametrize("angle, expected", [(0, 3.3e-4), (45, 5.4e-4), (90, 4.4e-4)])
def test_volume_per_joint_angle(model, angle, expected):
    p = packed(model)
    dl, moment_arm = joint_geometry(math.radians(angle), p)
    assert -air_volume_per_length(dl, p) * moment_arm == pytest.approx(expected, rel=0.03)
