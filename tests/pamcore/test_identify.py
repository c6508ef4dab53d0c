"""Identification on hidden plants (pamcore/identify/hidden.py): paper-sim with eight parameters off by
10-40 % and the hysteresis memory on, fitted from 3 recorded lift-hold-return runs and scored on a fourth
(docs/identification.md)."""

import numpy as np
import pytest

from pamcore.controllers import make_controller
from pamcore.identify import RecordedRun, identify, parameter_values, plant_for, rms_errors
from pamcore.identify.hidden import HYSTERETIC_PARAMETERS, changed_from_paper_sim, hidden_plant
from pamcore.params import ParameterError
from pamcore.plant import default_plant, hysteretic_plant
from pamcore.plant_file import plant_with_overrides
from pamcore.replay import replay
from pamcore.sim import initial_state, simulate
from pamcore.trajectory import lift_hold_return

# short, and within the rig's 30 deg/s: 10 -> 60 deg in 2 s
LIFT = lift_hold_return(
    rest_deg=10.0, hold_deg=60.0, rest_s=0.5, lift_s=2.0, hold_s=1.0, return_s=2.0, final_rest_s=0.5
)
RUNS = ((0.0, "ff+pid"), (23.0, "pid"), (45.0, "ff+fuzzy"))
HOLDOUT = (34.0, "ff+pid")


def record(plant, payload_kg: float, controller: str, seed: int) -> RecordedRun:
    r = simulate(make_controller(controller), LIFT, payload_kg, plant=plant, seed=seed)
    return RecordedRun(r.t, r.u, r.theta_measured, r.pressure_measured, r.payload_kg, name=f"{controller}@{payload_kg}")


def test_replay_is_the_simulators_plant_path(plant):
    r = simulate(make_controller("ff+pid"), LIFT, 23.0, plant=plant, seed=3)
    theta, pressure = np.empty(r.t.size), np.empty(r.t.size)
    x0 = initial_state(plant, LIFT.start_rad, 23.0)
    replay(plant.pack(), r.u, r.payload_kg, x0, plant.valve_delay_s / 1e-3, 1e-3, theta, pressure)
    assert np.array_equal(theta, r.theta) and np.array_equal(pressure, r.pressure_gauge)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_identifies_a_hidden_hysteretic_plant(seed):
    # the must-show (issue 21): paper-sim with eight parameters moved 10-40 % and the memory on, three runs
    # fitted and a fourth held out, the hysteretic preset as the base and paper-sim as the yardstick
    drawn = hidden_plant(seed)
    hidden, truth = drawn.plant, drawn.truth
    assert hidden.has_memory
    assert sum(0.1 <= abs(c) <= 0.4 for c in changed_from_paper_sim(hidden).values()) >= 6
    runs = [record(hidden, m, c, 10 * seed + k) for k, (m, c) in enumerate(RUNS)]
    held = record(hidden, *HOLDOUT, 10 * seed + 9)
    result = identify(runs, [held], hysteretic_plant(), HYSTERETIC_PARAMETERS, starts=1, seed=seed)
    fit = result.fit
    paper_angle_deg, paper_pressure_kpa = rms_errors(default_plant(), [held])
    assert fit["holdout_angle_rms_deg"] <= 0.5
    assert fit["holdout_pressure_rms_kpa"] <= 10.0
    assert fit["holdout_angle_rms_deg"] <= 0.5 * paper_angle_deg
    assert fit["holdout_pressure_rms_kpa"] <= 0.5 * paper_pressure_kpa
    identified = [n for n, ok in result.identifiable.items() if ok]
    assert len(identified) >= 6
    for name in identified:
        low, high = result.intervals[name]
        assert low <= truth[name] <= high, (name, truth[name], (low, high))
    for name, ok in result.identifiable.items():
        if not ok:  # not returned as noise: the base's value, and no interval
            assert result.intervals[name] is None
            assert result.parameters[name] == parameter_values(hysteretic_plant(), hysteretic_plant(), [name])[name]
    # the model is data: the overrides make the same plant again
    assert plant_with_overrides(hysteretic_plant(), result.overrides) == result.plant


def test_bad_input_names_the_field(plant):
    r = record(plant, 10.0, "pid", 0)
    with pytest.raises(ParameterError, match="parameters"):
        identify([r], [], plant, ["viscous_damping_nms", "friction"])
    with pytest.raises(ParameterError, match="runs"):
        identify([], [r], plant)
    with pytest.raises(ParameterError) as caught:
        RecordedRun(r.t[:50], r.u[:50], r.theta[:50], r.pressure[:50], r.payload_kg[:50], name="short")
    assert caught.value.field == "short.t"
    bad = r.theta.copy()
    bad[7] = np.nan
    with pytest.raises(ParameterError) as caught:
        RecordedRun(r.t, r.u, bad, r.pressure, r.payload_kg)
    assert caught.value.field == "run.theta" and "finite" in caught.value.reason


def test_what_the_runs_cannot_tell_is_reported_not_returned_as_noise(plant):
    from pamcore.trajectory import steps

    # held still at 30 deg: the arm hardly accelerates, so nothing in the runs depends on its inertia
    still = steps(initial_deg=30.0, steps_deg=[(0.5, 30.0)], duration_s=2.0)
    hidden = plant_for(plant, {"muscle_force_scale": 0.85, "inertia_scale": 1.5})
    runs = []
    for k, m in enumerate((10.0, 30.0)):
        r = simulate(make_controller("ff+pid"), still, m, plant=hidden, seed=k)
        runs.append(RecordedRun(r.t, r.u, r.theta_measured, r.pressure_measured, r.payload_kg))
    result = identify(runs, [], plant, ["muscle_force_scale", "inertia_scale"], starts=1)
    assert result.identifiable == {"muscle_force_scale": True, "inertia_scale": False}
    assert result.intervals["inertia_scale"] is None
    assert result.parameters["inertia_scale"] == plant.inertia_scale  # the base's, not a fitted guess
    low, high = result.intervals["muscle_force_scale"]
    assert low <= 0.85 <= high
    assert result.fit["holdout_angle_rms_deg"] is None  # nothing held out, nothing scored
