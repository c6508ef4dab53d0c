"""The report's claims, asserted from the same functions the report calls (issue 8: 'Must show')."""

import dataclasses
import json

import numpy as np
import pytest

from app.report.claims import NO, PARTLY, YES, claims, fig5_j_optimum, fig14_optimum
from app.report.figures import run_caption
from app.report.reproduce import write_report
from app.report.study import FIG6_FF_FUZZY, RIG, SIM, Study, disturbance

# The verdicts the report prints. A change of model or criterion that flips one must change this table
# too, on purpose, with the row's reason in the report.
EXPECTED = {
    "fig05.j_optimum": YES,
    "fig05.separate_optima": YES,
    "fig05.flat_basin": NO,
    "fig06.tracks": YES,
    "fig06.pressure_followed": YES,
    "fig06.pressure_grows": YES,
    "fig06.lift_error_grows": NO,
    "fig07.return_error": NO,
    "fig06_07.no_overshoot": NO,
    "fig08.metrics_disagree": YES,
    "fig08.combined_best": PARTLY,
    "fig08.best_error_oscillates": YES,
    "fig09.sim_predicts_gains": YES,
    "fig10.start_delay": YES,
    "fig10.delay_grows": YES,
    "fig10.error_grows": YES,
    "fig10.return_windup": PARTLY,
    "fig10.overshoot_past_rest": YES,
    "fig10.bound_cuts": YES,
    "fig10.bound_not_complete": YES,
    "fig11.similar_shape": YES,
    "fig11.no_overshoot": PARTLY,
    "fig11.short_of_hold": NO,
    "fig11.better_than_pid": PARTLY,
    "fig11.gradual_return": YES,
    "fig12.fuzzy_lag": NO,
    "fig12.fuzzy_lags_more": YES,
    "fig12.pid_slow_return": NO,
    "fig12.fuzzy_oscillates_more": NO,
    "fig12.pid_overshoot_persists": PARTLY,
    "fig13.agree_but_rest": YES,
    "fig13.final_rest_error": PARTLY,
    "fig14.optimum": YES,
    "fig14.km0_lags": PARTLY,
    "fig14.km0_lowest_rest_error": YES,
    "fig14.rest_error_grows": YES,
    "fig14.pressure_follows": YES,
    "fig15.all_stages": PARTLY,
    "fig15.less_oscillation": NO,
    "fig15.ff_beats_feedback": YES,
    "fig16.deflection": YES,
    "fig16.recovery": YES,
    "sec6.stable": YES,
}


@pytest.fixture(scope="module")
def study():
    return Study(quick=True).run_all()


@pytest.fixture(scope="module")
def rows(study):
    return {c.key: c for c in claims(study)}


def test_the_table_has_every_claim_and_can_say_no(rows):
    assert len(rows) >= 20
    assert set(rows) == set(EXPECTED)
    verdicts = [c.verdict for c in rows.values()]
    assert NO in verdicts and PARTLY in verdicts
    for c in rows.values():
        assert c.verdict in (YES, PARTLY, NO)
        assert bool(c.why) == (c.verdict != YES), c.key  # every "partly" and "no" says why, a "yes" does not
        assert "yes if" in c.criterion, c.key


@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_verdict(rows, key):
    assert rows[key].verdict == EXPECTED[key], rows[key]


def test_fig5_j_optimum_is_the_papers_and_the_nu_and_omega_optima_lie_elsewhere(study):
    g = study.fig5
    g1, h = g.best("j")
    assert abs(g1 - 0.45) <= 0.1 + 1e-9 and abs(h - 0.65) <= 0.15 + 1e-9
    assert g.best("nu") != (g1, h) and g.best("omega") != (g1, h) and g.best("nu") != g.best("omega")
    # the grid covers the paper's range around its optimum on both sides
    assert g.x[0] < 0.3 and g.x[-1] > 0.9 and g.y[0] < 0.4 and g.y[-1] > 1.5


def test_a_criterion_can_fail(study):
    # the same claim function on a sweep whose J optimum sits far from the paper's says "no"
    g = study.fig5
    far = np.ones_like(g.j) * 3.0
    far[-1, -1] = 1.0
    moved = dataclasses.replace(study, fig5=dataclasses.replace(g, j=far))
    assert fig5_j_optimum(moved).verdict == NO
    shifted = dataclasses.replace(study, km_values=study.km_values + 1.0)
    assert fig14_optimum(shifted).verdict == NO


@pytest.mark.parametrize("payload", [11.0, 23.0, 45.0])
def test_feedforward_beats_feedback_alone(study, payload):
    rms = {c: study.get(RIG, c, payload).metrics.overall.rms_error_deg for c in ("pid", "fuzzy", "ff+pid", "ff+fuzzy")}
    assert max(rms["ff+pid"], rms["ff+fuzzy"]) < min(rms["pid"], rms["fuzzy"])


def test_lift_error_growing_with_payload_does_not_hold_and_the_report_says_why(study, rows):
    # issue 2 found it on the old plant; with k_M = 1.0 (the paper's Fig 6) 11 kg starts inside the deficit
    lift = [study.get(SIM, "ff+fuzzy", p, FIG6_FF_FUZZY).metrics.phases["lift"].rms_error_deg for p in (11, 23, 45)]
    assert lift[0] > lift[1]
    assert rows["fig06.lift_error_grows"].verdict == NO and "deficit" in rows["fig06.lift_error_grows"].why


def test_pid_undershoot_at_34_kg_is_cut_by_60_percent_by_an_integral_bound(study):
    off = study.get(RIG, "pid", 34.0).metrics.overall.undershoot_deg
    bounded = study.windup_bounded.metrics.overall.undershoot_deg
    assert off > 2.0
    assert bounded <= 0.4 * off


def test_payload_added_at_hold_deflects_ff_pid_5_to_15_deg_and_recovers_within_5_s(study):
    d = study.disturbance
    assert 5.0 <= d.deflection_deg <= 15.0
    assert d.recovered_after_s <= 5.0


def test_disturbance_with_a_base_load():
    d = disturbance(base_kg=11.0)
    assert 5.0 <= d.deflection_deg <= 15.0


def test_no_listed_gain_set_grows_an_oscillation(study):
    assert len(study.stability) == 15
    for s in study.stability:
        assert s.bounded, s


def test_km_optimum_on_rig_like_lies_in_0_3_to_0_8(study):
    rms = [r.metrics.overall.rms_error_deg for r in study.km_runs]
    best = study.km_values[int(np.argmin(rms))]
    assert 0.3 <= best <= 0.8
    assert rms[0] - min(rms) > 0.2 and rms[-1] - min(rms) > 0.5  # an interior optimum, not a plateau


def test_runs_are_scored_on_the_measured_angle_with_the_true_one_beside(study):
    r = study.get(RIG, "pid", 23.0)
    assert r.metrics.overall.rms_error_deg != r.true_metrics.overall.rms_error_deg
    assert r.metrics.overall.rms_error_deg == pytest.approx(r.true_metrics.overall.rms_error_deg, abs=0.1)


def test_captions_read_the_gains_from_the_run(study):
    r = study.get(SIM, "ff+fuzzy", 11.0, FIG6_FF_FUZZY)
    assert run_caption(r) == "ff+fuzzy (g1 0.4, g2 0.3, h 0.7, k_M 1)"
    assert run_caption(study.windup_bounded) == "pid (k_P 1.4, k_I 2.5, k_D 0, |k_I ∫e| ≤ 0.3 V)"


def test_report_writes_markdown_plots_and_the_same_table_as_json(study, rows, tmp_path):
    report = write_report(tmp_path, study=study)
    text = report.read_text()
    data = json.loads((tmp_path / "report.json").read_text())
    assert [c["key"] for c in data["claims"]] == list(rows)
    assert [c["verdict"] for c in data["claims"]] == [c.verdict for c in rows.values()]
    assert data["plants"] == {"simulation_figures": SIM, "experimental_figures": RIG}
    assert text.count("| **no** |") == sum(c.verdict == NO for c in rows.values())
    assert "Plant: **paper-sim**." in text and "Plant: **rig-like**." in text
    assert "0.663 MPa" in text
    for repr_mark in ("{'", "np.float", "array(", "Run(", "nan"):  # no Python reprs or missing numbers in the text
        assert repr_mark not in text, repr_mark
    for name in ("fig05_fuzzy_sweep.png", "fig06_ff_fuzzy.png", "fig07_ff_pid.png", "fig14_km_sweep.png"):
        assert (tmp_path / name).stat().st_size > 10_000
