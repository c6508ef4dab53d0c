"""The report's claims, asserted from the same functions the report calls (issue 8: 'Must show')."""

import dataclasses
import json

import numpy as np
import pytest

from app.report import model_vs_rig
from app.report.claims import (
    NO,
    PARTLY,
    SEEDS,
    UNTESTABLE,
    YES,
    claims,
    fig5_j_optimum,
    fig14_optimum,
    over_seeds,
)
from app.report.claims.fig05 import sec41_similar_maps
from app.report.claims.fig08_09 import fig9_trends
from app.report.claims.fig16_sec6 import sec6_stable
from app.report.figures import run_caption
from app.report.reproduce import write_report
from app.report.study import (
    FIG5_STEP,
    FIG6_FF_FUZZY,
    RIG,
    SIM,
    OpenLoop,
    Study,
    disturbance,
    fig5_grid,
    hold_cycle_variants,
)

# The verdicts at seed 0 (the report takes them over SEEDS). A change of model or criterion that flips one
# must change this table too, on purpose, with the row's reason in the report.
EXPECTED = {
    "fig05.j_optimum": YES,
    "fig05.separate_optima": YES,
    "fig05.flat_basin": NO,
    "sec4_1.similar_maps": YES,
    "fig06.tracks": YES,
    "fig06.pressure_followed": YES,
    "fig06.pressure_grows": YES,
    "fig06.lift_error_grows": NO,
    "fig07.return_error": NO,
    "fig06_07.no_overshoot": NO,
    "fig06_07.smooth": NO,
    "fig08.metrics_disagree": YES,
    "fig08.combined_best": PARTLY,
    "fig08.best_error_oscillates": YES,
    "fig08.smooth_and_combined_close": NO,
    "fig08.second_minimum": NO,
    "fig09.sim_predicts_gains": PARTLY,
    "fig09.trends": PARTLY,  # issue 22: now its quote alone, g2 and h against g1
    "fig10.start_delay": YES,
    "fig10.delay_grows": YES,
    "fig10.error_grows": YES,
    "fig10.return_windup": PARTLY,
    "fig10.overshoot_past_rest": PARTLY,
    "fig10.hold_converges": NO,
    "fig10.bound_cuts": YES,
    "fig10.bound_not_complete": YES,
    "fig11.similar_shape": YES,
    "fig11.no_overshoot": PARTLY,
    "fig11.short_of_hold": NO,
    "fig11.better_than_pid": PARTLY,
    "fig11.gradual_return": YES,
    "fig11.lift_oscillation": YES,
    "fig12.fuzzy_lag": NO,
    "fig12.fuzzy_lags_more": YES,
    "fig12.pid_slow_return": NO,
    "fig12.fuzzy_oscillates_more": NO,
    "fig12.pid_overshoot_persists": PARTLY,
    "fig13.agree_but_rest": UNTESTABLE,
    "fig13.final_rest_error": PARTLY,
    "fig14.optimum": YES,
    "fig14.km0_lags": PARTLY,
    "fig14.km0_lowest_rest_error": YES,
    "fig14.rest_error_grows": YES,
    "fig14.pressure_follows": YES,
    "fig14.faster_turns": YES,
    "fig15.all_stages": PARTLY,
    "fig15.less_oscillation": NO,
    "fig15.ff_beats_feedback": YES,
    "fig15.pressure_delay_small": NO,
    "fig15.pressure_no_overshoot": NO,
    "fig16.deflection": YES,
    "fig16.recovery": YES,
    "sec6.stable": YES,
    "sec3_1_1.low_pass": NO,
    "text.higher_supply": YES,
    "conclusions.pid_lift": YES,
    "conclusions.robust_to_payload": YES,
}
CALIBRATED = {"fig05.j_optimum", "fig14.optimum"}


@pytest.fixture(scope="module")
def study():
    return Study(quick=True).run_all()


@pytest.fixture(scope="module")
def rows(study):
    return {c.key: c for c in claims(study)}


def test_the_table_has_every_claim_and_can_say_no(rows):
    assert len(rows) >= 55
    assert set(rows) == set(EXPECTED)
    verdicts = [c.verdict for c in rows.values()]
    assert NO in verdicts and PARTLY in verdicts
    for c in rows.values():
        assert c.verdict in (YES, PARTLY, NO, UNTESTABLE)
        assert bool(c.why) == (c.verdict != YES), c.key  # every "partly" and "no" says why, a "yes" does not
        assert ("yes if" in c.criterion) != (c.verdict == UNTESTABLE), c.key
        assert c.paper, c.key


def test_rows_calibrated_to_their_figure_are_marked_and_the_rest_are_not(rows):
    assert {k for k, c in rows.items() if c.calibrated} == CALIBRATED


@pytest.fixture(scope="module")
def seed1_rows():
    return claims(Study(quick=True, seed=1).run_all())


def test_seeds_that_disagree_make_the_row_partly_and_say_so(rows, seed1_rows):
    first = list(rows.values())
    merged = {c.key: c for c in over_seeds((0, 1), [first, seed1_rows])}
    for c0, c1 in zip(first, seed1_rows, strict=True):
        m = merged[c0.key]
        assert m.seeds == (0, 1) and m.seed_verdicts == (c0.verdict, c1.verdict)
        assert m.seed_measured == (c0.measured, c1.measured)
        if c0.verdict == c1.verdict:
            assert m.verdict == c0.verdict
        else:
            assert m.verdict == PARTLY and m.why.startswith("depends on the seed"), m
    # a row that says yes at one seed and no at another is "partly", whatever the first seed said
    flipped = [dataclasses.replace(c, verdict=NO, why="fails at this seed") for c in first]
    tied = {c.key: c for c in over_seeds((0, 7), [first, flipped])}
    assert tied["fig05.j_optimum"].verdict == PARTLY
    assert "yes at seed 0" in tied["fig05.j_optimum"].why and "no at seed 7" in tied["fig05.j_optimum"].why
    assert len(SEEDS) >= 5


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
    # an equilibrium whose swing is still a third of its first one after 9 s is not "stable"
    ringing = [*study.open_loop, OpenLoop(60.0, 23.0, 6.0, 2.0, 55.0)]
    assert sec6_stable(dataclasses.replace(study, open_loop=ringing)).verdict == NO


def test_fig5_optimum_is_converged_the_next_finer_grid_moves_it_less_than_one_step(study):
    here = study.fig5.best("j")
    finer = fig5_grid(SIM, (FIG5_STEP[0] / 2, FIG5_STEP[1] / 2)).best("j")
    assert abs(finer[0] - here[0]) < FIG5_STEP[0] - 1e-9
    assert abs(finer[1] - here[1]) < FIG5_STEP[1] - 1e-9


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
    for c in data["claims"]:
        assert {"verdict", "seed_verdicts", "criterion", "calibrated", "paper"} <= set(c)
    assert data["plants"] == {"simulation_figures": SIM, "experimental_figures": RIG}
    assert text.count("| **no** |") == sum(c.verdict == NO and not c.calibrated for c in rows.values())
    assert "Plant: **paper-sim**." in text and "Plant: **rig-like**." in text
    assert "0.663 MPa" in text
    for repr_mark in ("{'", "np.float", "array(", "Run(", "nan"):  # no Python reprs or missing numbers in the text
        assert repr_mark not in text, repr_mark
    for name in ("fig05_fuzzy_sweep.png", "fig06_ff_fuzzy.png", "fig07_ff_pid.png", "fig14_km_sweep.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_pid_hold_limit_cycle_is_the_integral_not_the_dead_band_or_the_damping():
    # docs/model.md §7: the 13-15° hold cycle stays with a smaller dead band and more damping, goes with k_I 0
    v = hold_cycle_variants(RIG, 23.0)
    assert v["as modelled"] > 10.0
    assert v["dead band 0.01 V (from 0.1 V)"] > 10.0 and v["damping b 40 (from 20)"] > 10.0
    assert v["k_I 0 (from 2.5)"] < 3.0 and v["k_P 5 (from 1.4)"] < 3.0


def test_sec41_similar_maps_tests_the_pid_map_alone_and_can_say_no(study):
    g = study.fig9_pid[SIM, 23.0]
    assert "PID" in sec41_similar_maps(study).measured and "fuzzy" not in sec41_similar_maps(study).measured
    # ν made to share ω's optimum: Fig 5's separate optima are gone from the PID map
    i, k = np.unravel_index(int(np.argmin(g.omega)), g.omega.shape)
    nu = np.ones_like(g.nu)
    nu[i, k] = 0.0
    same = {**study.fig9_pid, (SIM, 23.0): dataclasses.replace(g, nu=nu)}
    assert sec41_similar_maps(dataclasses.replace(study, fig9_pid=same)).verdict == NO
    # the fuzzy maps no longer enter it
    other = {k: dataclasses.replace(v, nu=np.zeros_like(v.nu)) for k, v in study.fig9_fuzzy.items()}
    assert sec41_similar_maps(dataclasses.replace(study, fig9_fuzzy=other)).verdict == rows_verdict(study)


def rows_verdict(study):
    return sec41_similar_maps(study).verdict


def _rig_maps(study, flip_axis):
    """The rig plant's fuzzy maps replaced by the simulation's, reversed along one gain."""
    gh, g2 = study.fig9_fuzzy[SIM, 23.0], study.fig9_g2[SIM]
    fuzzy = {**study.fig9_fuzzy, (RIG, 23.0): dataclasses.replace(gh, j=np.flip(gh.j, axis=flip_axis))}
    return dataclasses.replace(
        study,
        fig9_fuzzy=fuzzy,
        fig9_g2={**study.fig9_g2, RIG: dataclasses.replace(g2, j=np.flip(g2.j, axis=flip_axis))},
    )


def test_fig9_trends_compares_g2_and_h_with_g1_and_can_say_no_or_yes(study):
    c = fig9_trends(study)
    assert "g2" in c.measured and "h" in c.measured and "PID" not in c.measured
    # the rig's maps as the simulation's with h (and g2) reversed: g1's trend agrees exactly, theirs do not
    assert fig9_trends(_rig_maps(study, 1)).verdict == NO
    # with g1 reversed instead, h and g2 agree exactly and g1 does not
    assert fig9_trends(_rig_maps(study, 0)).verdict == YES


def test_model_vs_rig_lists_exactly_the_rows_whose_verdict_changes(study, rows):
    first = list(rows.values())
    merged = over_seeds((0,), [first])
    assert model_vs_rig.changed(merged, first, 0) == []
    flipped = [
        dataclasses.replace(c, verdict=NO if c.verdict != NO else YES) if c.key == "fig10.start_delay" else c
        for c in first
    ]
    ch = model_vs_rig.changed(merged, flipped, 0)
    assert [x.key for x in ch] == ["fig10.start_delay"] and ch[0].reference == rows["fig10.start_delay"].verdict
    with pytest.raises(ValueError):
        model_vs_rig.changed(merged, first[:-1], 0)


def test_model_vs_rig_on_the_hysteretic_plant(rows):
    merged = over_seeds((0,), [list(rows.values())])
    changes = model_vs_rig.compare(merged, 0, quick=True)
    for ch in changes:
        assert ch.reference != ch.alternative and ch.key in rows
    text = "\n".join(model_vs_rig.section(changes, len(merged), 0, RIG))
    assert f"{len(changes)} of {len(merged)} rows change verdict" in text
