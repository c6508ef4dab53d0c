"""The report's "beyond the paper" section: the cascade against issue 23's targets, counted apart."""

import dataclasses

import pytest

from app.report import beyond
from app.report.claims import NO, PARTLY, YES
from app.report.study import RIG, SIM


@pytest.fixture(scope="module")
def result():
    return beyond.study(0)


@pytest.fixture(scope="module")
def rows(result):
    return {c.key: c for c in beyond.targets(result)}


def test_every_controller_at_every_payload_on_both_plants(result):
    assert set(result.table) == {(p, c) for p in (SIM, RIG) for c in beyond.CONTROLLERS}
    for row in result.table.values():
        assert len(row.rms_error_deg) == len(row.omega) == len(row.hold_ptp_deg) == len(beyond.PAYLOADS_KG)
        assert all(0.0 < v < 30.0 for v in row.rms_error_deg)
    # the paper's PID hold limit cycle (issue 22) shows in the same table; the cascade's hold is far calmer
    assert max(result.table[RIG, "pid"].hold_ptp_deg[1:4]) > 5.0
    assert max(result.table[RIG, "cascade"].hold_ptp_deg) < 0.5 * max(result.table[RIG, "pid"].hold_ptp_deg)


def test_four_targets_per_plant_with_a_verdict_and_a_reason_when_not_met(rows):
    assert len(rows) == 8
    for c in rows.values():
        assert c.verdict in (YES, PARTLY, NO)
        assert bool(c.why) == (c.verdict != YES), c.key
        assert "issue 23" in c.paper and "not the paper's" in c.paper
        assert "yes if" in c.criterion


def test_a_target_can_fail(result):
    worse = dataclasses.replace(result.table[SIM, "cascade"], rms_error_deg=(0.5, 0.5, 0.5, 0.5, 1.4))
    rows = {
        c.key: c for c in beyond.targets(dataclasses.replace(result, table={**result.table, (SIM, "cascade"): worse}))
    }
    assert rows[f"beyond.{SIM}.rms_every_payload"].verdict == NO
    assert rows[f"beyond.{SIM}.rms_45kg"].verdict in (NO, PARTLY)
    slow = beyond.Step(deflection_deg=7.0, recovered_after_s=4.0)
    rows = {
        c.key: c for c in beyond.targets(dataclasses.replace(result, steps={**result.steps, (RIG, "cascade"): slow}))
    }
    assert rows[f"beyond.{RIG}.payload_step"].verdict == NO


def test_section_counts_the_targets_apart(result, rows):
    text = "\n".join(beyond.section(result, list(rows.values())))
    assert "## Beyond the paper" in text and "8 target rows, counted apart from the paper's claims" in text
    for c in beyond.CONTROLLERS:
        assert f"| {c} | RMS [deg] |" in text
    data = beyond.as_json(result, list(rows.values()))
    assert set(data["controllers"]) == {SIM, RIG} and len(data["targets"]) == 8
