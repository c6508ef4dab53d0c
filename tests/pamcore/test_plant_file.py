import dataclasses
import math

import numpy as np
import pytest

from pamcore.identify import DEFAULT_PARAMETERS, PARAMETERS, parameter_values, plant_for
from pamcore.params import ParameterError
from pamcore.plant import default_plant, rig_like_plant
from pamcore.plant_file import overrides_of, plant_with_overrides


def test_overrides_apply_on_the_preset_and_leave_it_unchanged(plant):
    out = plant_with_overrides(plant, {"friction_scale": 1.3, "valve": {"discharge_coefficient": 0.7}})
    assert out.friction_scale == 1.3 and out.valve.discharge_coefficient == 0.7
    assert out.muscle_force_scale == plant.muscle_force_scale  # the preset's mismatch is kept
    assert plant.friction_scale == 1.1 and plant.valve.discharge_coefficient == 0.8
    assert plant_with_overrides(plant, {}) == plant


def test_overrides_of_is_the_inverse():
    base = default_plant()
    target = dataclasses.replace(
        rig_like_plant(),
        valve=dataclasses.replace(
            base.valve, table_u_v=(0.0, 0.2, 0.3, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0)
        ),
        arm=dataclasses.replace(base.arm, coulomb_nm=3.5),
        muscle=dataclasses.replace(base.muscle, count=3),
    )
    overrides = overrides_of(target, base)
    assert overrides["low_pressure_deficit_pa"] == 150e3
    assert overrides["arm"] == {"coulomb_nm": 3.5} and overrides["muscle"] == {"count": 3}
    assert overrides["valve"]["table_u_v"][1] == 0.2
    assert plant_with_overrides(base, overrides) == target
    assert overrides_of(base, base) == {}


@pytest.mark.parametrize(
    ("overrides", "field", "reason"),
    [
        ({"frictions_scale": 1.0}, "frictions_scale", "is not a parameter"),
        ({"valve": {"discharge_coeficient": 0.7}}, "valve.discharge_coeficient", "is not a parameter"),
        ({"friction_scale": 9.0}, "friction_scale", "outside [0.5, 2.0]"),
        ({"arm": {"viscous_nms": -1.0}}, "arm.viscous_nms", "outside"),
        ({"valve": {"discharge_coefficient": math.nan}}, "valve.discharge_coefficient", "finite"),
        ({"muscle_force_scale": "1.0"}, "muscle_force_scale", "must be a number"),
        ({"muscle_force_scale": True}, "muscle_force_scale", "must be a number"),
        ({"valve": 0.7}, "valve", "must be an object"),
        ({"muscle": {"count": 2.5}}, "muscle.count", "whole number"),
        ({"muscle": {"count": 0}}, "muscle.count", "1 to 32"),
        ({"valve": {"table_u_v": [0.0, 6.0]}}, "valve.table_u_v", ""),
        ({"valve": {"table_u_v": "0,5"}}, "valve.table_u_v", "list of numbers"),
    ],
)
def test_bad_overrides_name_the_field_and_the_reason(plant, overrides, field, reason):
    with pytest.raises(ParameterError) as caught:
        plant_with_overrides(plant, overrides)
    assert caught.value.field == field
    assert reason in caught.value.reason


def test_identification_parameters_round_trip_through_real_fields(plant):
    values = {
        "viscous_damping_nms": 30.0,
        "coulomb_friction_nm": 1.5,
        "muscle_force_scale": 0.8,
        "low_pressure_deficit_pa": 120e3,
        "valve_discharge_scale": 0.75,
        "valve_dead_band_v": 0.13,
        "dead_time_s": 0.008,
        "inertia_scale": 1.2,
        "payload_offset_kg": 2.0,
    }
    assert set(values) == set(DEFAULT_PARAMETERS)
    out = plant_for(plant, values)
    got = parameter_values(out, plant, list(values))
    assert got == pytest.approx(values, rel=1e-12, abs=1e-12)
    # as data: the same plant again from a plant file's overrides
    assert plant_with_overrides(plant, overrides_of(out, plant)) == out
    assert out.valve.table_u_v[1] == pytest.approx(0.13) and out.valve.table_u_v[-1] == 5.0
    assert np.all(np.diff(out.valve.table_u_v) > 0)
    assert set(PARAMETERS) >= set(DEFAULT_PARAMETERS)


def test_a_payload_offset_is_a_heavier_payload_to_gravity_and_inertia(plant):
    from pamcore.arm import gravity_torque, total_inertia

    offset = plant_for(plant, {"payload_offset_kg": 3.0, "inertia_scale": 1.3}).pack()
    heavier = plant_for(plant, {"inertia_scale": 1.3}).pack()
    for theta in (0.2, 0.9, 1.4):
        assert gravity_torque(theta, 10.0, offset) == pytest.approx(gravity_torque(theta, 13.0, heavier), rel=1e-12)
    assert total_inertia(10.0, offset) == pytest.approx(total_inertia(13.0, heavier), rel=1e-12)
