"""The cascade controller (pamcore/controllers/cascade.py, docs/model.md §9) against issue 23's targets, with
one gain set (its defaults) on the default lift-hold-return, scored as `pamlab simulate` scores a run (the
measured angle; omega on its 5-Hz low-pass), the hold's peak-to-peak on the true angle (what a person in
the sling feels: the sensor alone reads 0.15-deg steps and 0.1 deg of noise)."""

import math

import numpy as np
import pytest

from pamcore.controllers import Measurement, Reference, cascade, make_controller
from pamcore.controllers.gains import CascadeGains
from pamcore.metrics import CURVATURE_CUTOFF_HZ, score, score_batch
from pamcore.params import ParameterError
from pamcore.plant import plant_preset
from pamcore.sim import simulate, simulate_batch
from pamcore.trajectory import PayloadChange, lift_hold_return

DT = 1e-3
PAYLOADS = [0.0, 11.0, 23.0, 34.0, 45.0]
TRAJECTORY = lift_hold_return()


def _table(plant: str) -> dict[str, np.ndarray]:
    c = make_controller("cascade")
    b = simulate_batch(c, [c.gains], PAYLOADS, TRAJECTORY, plant=plant_preset(plant))
    s = score_batch(b.t, b.theta_desired, b.theta_measured, TRAJECTORY.phases, CURVATURE_CUTOFF_HZ)
    end = int(round(TRAJECTORY.phase("hold").end_s / DT))
    hold_pp = np.degrees(np.ptp(b.theta[:, end - 3000 : end], axis=1))
    return {"rms": s.rms_error_deg, "omega": s.omega, "hold_pp": hold_pp}


@pytest.fixture(scope="module", params=["paper-sim", "rig-like", "hysteretic"])
def table(request: pytest.FixtureRequest) -> tuple[str, dict[str, np.ndarray]]:
    return request.param, _table(request.param)


def test_45_kg_halves_ff_fuzzy_error_and_is_smoother():
    tr = TRAJECTORY
    runs = {n: simulate(make_controller(n), tr, 45.0, plant=plant_preset("paper-sim")) for n in ("cascade", "ff+fuzzy")}
    m = {n: score(r.t, r.theta_desired, r.theta_measured, tr.phases, CURVATURE_CUTOFF_HZ) for n, r in runs.items()}
    # measured: cascade 0.29 deg, omega 8.2; ff+fuzzy 2.06 deg, omega 8.67
    assert m["ff+fuzzy"].overall.rms_error_deg == pytest.approx(2.06, abs=0.05)
    assert m["cascade"].overall.rms_error_deg <= 1.0
    assert m["cascade"].overall.rms_error_deg == pytest.approx(0.29, abs=0.1)
    assert m["cascade"].overall.omega <= m["ff+fuzzy"].overall.omega


def test_one_gain_set_tracks_every_payload_within_1_3_deg(table):
    plant, t = table
    # measured paper-sim 0.94, 0.26, 0.28, 0.35, 0.29 deg at 0-45 kg
    assert np.all(t["rms"] <= 1.3), (plant, t["rms"])
    assert np.all(t["rms"][1:] <= 0.6), (plant, t["rms"])


def test_hold_is_still_within_half_a_degree_at_every_payload(table):
    plant, t = table
    # measured paper-sim 0.35, 0.39, 0.17, 0.07, 0.09 deg peak-to-peak over the hold's last 3 s
    assert np.all(t["hold_pp"] <= 0.5), (plant, t["hold_pp"])


@pytest.mark.parametrize("plant", ["paper-sim", "rig-like", "hysteretic"])
@pytest.mark.parametrize("start_kg", [0.0, 18.0])
def test_a_person_getting_in_during_the_hold_deflects_little_and_briefly(plant, start_kg):
    """27 kg more over 2 s from 1 s into a 10-s hold; the controller is not told (its estimate adapts)."""
    tr = lift_hold_return(hold_s=10.0, return_s=2.0, final_rest_s=1.0)
    change = PayloadChange(11.0, start_kg + 27.0, 2.0)
    c = make_controller("cascade")
    b = simulate_batch(c, [c.gains], [start_kg], tr, plant=plant_preset(plant), payload_changes=(change,))
    error = np.degrees(b.theta_desired - b.theta[0])
    window = (b.t >= change.time_s) & (b.t < tr.phase("hold").end_s)
    outside = np.flatnonzero(window & (np.abs(error) > 1.0))
    back_s = (b.t[outside[-1]] if outside.size else change.time_s) - change.time_s
    # measured paper-sim: 2.8 deg at 0 kg, 2.1 deg at 18 kg; within 1 deg 2.4 s after the person starts
    assert np.max(np.abs(error[window])) <= 5.0
    assert back_s <= 3.0


def test_align_continues_the_previous_command():
    c = make_controller("cascade")
    ref, meas = Reference(math.radians(60.0), 0.1), Measurement(math.radians(59.0), 3.5e5, 23.0)
    c.align(0.8, ref, meas)
    first = c.update(0.0, DT, ref, meas)
    assert first.u == pytest.approx(0.8, abs=1e-3)


def test_a_live_gain_change_does_not_jump_the_output():
    c = make_controller("cascade")
    ref = Reference(math.radians(60.0))
    for i in range(500):
        before = c.update(i * DT, DT, ref, Measurement(math.radians(59.5), 3.0e5, 23.0))
    c.set_gains(CascadeGains(bandwidth_hz=3.0, damping=0.7))
    after = c.update(0.5, DT, ref, Measurement(math.radians(59.5), 3.0e5, 23.0))
    assert abs(after.u - before.u) < 0.05


def test_a_newly_told_payload_moves_the_prior_not_the_command():
    c = make_controller("cascade")
    ref = Reference(math.radians(60.0))
    for i in range(500):
        before = c.update(i * DT, DT, ref, Measurement(math.radians(59.5), 3.0e5, 10.0))
    estimate = c.state[cascade.S_PAYLOAD_DELTA] + 10.0
    after = c.update(0.5, DT, ref, Measurement(math.radians(59.5), 3.0e5, 30.0))
    assert abs(after.u - before.u) < 0.05
    assert c.state[cascade.S_PAYLOAD_DELTA] + 30.0 == pytest.approx(estimate, abs=0.01)


def test_a_start_from_rest_holds_the_pressure_it_finds():
    c = make_controller("cascade")
    ref = Reference(math.radians(10.0))
    first = c.update(0.0, DT, ref, Measurement(math.radians(10.0), 6.9e4, 0.0))
    assert abs(first.u) < 0.11  # within the valve's dead band: no flow either way


def test_terms_split_the_command_into_model_and_correction():
    c = make_controller("cascade")
    ref = Reference(math.radians(40.0), 0.2)
    for i in range(300):
        cmd = c.update(i * DT, DT, ref, Measurement(math.radians(38.0), 2.0e5, 23.0))
    assert cmd.feedforward + cmd.feedback == pytest.approx(cmd.u, abs=1e-12)
    assert cmd.pressure_desired_gauge > 2.0e5  # behind the reference: it asks for more pressure


@pytest.mark.parametrize(
    "gains",
    [{"bandwidth_hz": math.nan}, {"bandwidth_hz": 0.0}, {"adaptation": -1.0}, {"pressure_gain": math.inf}],
)
def test_bad_gains_are_refused(gains):
    with pytest.raises(ParameterError):
        make_controller("cascade", gains)


def test_the_paper_s_gain_names_are_not_its_own():
    with pytest.raises(ParameterError, match="not a gain"):
        make_controller("cascade", {"k_p": 5.0})
