"""The paper's findings on the default plant and trajectory (issue: 'Must show')."""

import pytest

from app.report.study import Study, disturbance, stability


@pytest.fixture(scope="module")
def study():
    return Study(quick=True).run_all()


def finding(study, claim_start):
    matches = [f for f in study.findings() if f.claim.startswith(claim_start)]
    assert len(matches) >= 1, claim_start
    return matches


@pytest.mark.parametrize("payload", [11.0, 23.0, 45.0])
def test_feedforward_beats_feedback_alone(study, payload):
    rms = {c: study.get(c, payload).metrics.overall.rms_error_deg for c in ("pid", "fuzzy", "ff+pid", "ff+fuzzy")}
    assert max(rms["ff+pid"], rms["ff+fuzzy"]) < min(rms["pid"], rms["fuzzy"])


def test_lift_error_of_ff_fuzzy_grows_with_payload(study):
    lift = [study.get("ff+fuzzy", p).metrics.phases["lift"].rms_error_deg for p in (11.0, 23.0, 34.0, 45.0)]
    assert lift[0] < lift[1] < lift[2] < lift[3]
    assert lift[-1] - lift[0] > 1.0


def test_pid_at_34_kg_undershoots_and_an_integral_bound_cuts_it(study):
    off = study.windup["off"].metrics.overall.undershoot_deg
    bounded = study.windup["bounded"].metrics.overall.undershoot_deg
    assert off > 5.0
    assert bounded <= 0.4 * off


@pytest.mark.parametrize("payload", [11.0, 23.0, 34.0])
def test_fuzzy_alone_lags_the_lift_by_half_to_one_and_a_bit_seconds(study, payload):
    assert 0.5 <= study.get("fuzzy", payload).metrics.overall.lag_s <= 1.2


def test_km_sweep_has_an_interior_optimum(study):
    rms = [r.metrics.overall.rms_error_deg for r in study.km_runs]
    best = rms.index(min(rms))
    assert 0 < best < len(rms) - 1
    assert rms[0] - rms[best] > 0.5 and rms[-1] - rms[best] > 0.1


def test_payload_added_at_hold_deflects_ff_pid_5_to_15_deg_and_recovers_within_5_s(study):
    d = study.disturbance
    assert 5.0 <= d.deflection_deg <= 15.0
    assert d.recovered_after_s <= 5.0


def test_no_listed_gain_set_grows_an_oscillation(study):
    assert len(study.stability) == 15
    for s in study.stability:
        assert s.bounded, s


def test_pid_hunts_in_a_bounded_band_at_11_and_34_kg():
    for payload in (11.0, 34.0):
        s = stability("pid", payload)
        assert s.bounded and s.late_ptp_deg < 20.0


def test_disturbance_with_a_base_load():
    d = disturbance(base_kg=11.0)
    assert 5.0 <= d.deflection_deg <= 15.0


def test_every_finding_the_report_prints_holds(study):
    assert [f.claim for f in study.findings() if not f.holds] == []


def test_fuzzy_sweep_has_an_interior_optimum(study):
    sweep = study.sweep
    assert sweep.g1[0] < sweep.best_g1 < sweep.g1[-1] and sweep.h[0] < sweep.best_h < sweep.h[-1]


def test_fuzzy_sweep_shapes(study):
    sweep = study.sweep
    assert sweep.j.shape == (6, 6)
    # J >= 1, with equality only where one gain set is best at both nu and omega
    assert sweep.j.min() >= 1.0
    assert sweep.j[list(sweep.g1).index(sweep.best_g1), list(sweep.h).index(sweep.best_h)] == sweep.j.min()
    assert (sweep.nu > 0).all() and (sweep.omega > 0).all()
