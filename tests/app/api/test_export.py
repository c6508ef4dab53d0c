"""Exports of a 19-s run: MCAP read back with the mcap reader sample for sample, CSV with full-precision times."""

from __future__ import annotations

import csv
import io
import json
import math
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from app.services.mcap_export import EVENTS_TOPIC, SIGNAL_GROUPS, STATE_NAME, state_name
from tests.app.conftest import Server
from tests.support.wait import run_ended

MCAP_MAGIC = b"\x89MCAP0\r\n"  # the MCAP spec's magic, at the start and at the end of a file
# the paper's 5-s lift under FF + PID rings around its ramp at up to 57 deg/s (issue 23): admission refuses
# it (docs/admission.md); an 8-s lift and return stay within the 30-deg/s limit. The rests and the hold are
# cut to 1 s: the exports' size is what matters here, not the full run's figures
TRAJECTORY = {"kind": "lift-hold-return", "lift_s": 8, "return_s": 8, "rest_s": 1, "hold_s": 1, "final_rest_s": 1}
RUN = {"payload_kg": 23, "controller": "ff+pid", "trajectory": TRAJECTORY}
RUN_S = 1.0 + 8.0 + 1.0 + 8.0 + 1.0  # rest, lift, hold, return, final rest


def _completed_run(server: Server) -> tuple[object, int]:
    admin = server.client(server.token())
    created = admin.post("/api/runs", json=RUN)
    assert created.status_code == 201, created.text
    run_id = created.json()["id"]
    time.sleep(8.0)
    assert admin.patch("/api/controller/gains", json={"gains": {"k_p": 6.0}}).status_code == 200
    run = run_ended(admin, run_id, 60.0)
    assert run["status"] == "completed", run
    return admin, run_id


def _assert_close(values: list, expected: list, where: tuple[str, str]) -> None:
    """Each value as `value == pytest.approx(expected, rel=1e-12, abs=1e-12)` judges it, None where the
    expected is None; in one numpy pass (19 000 approx calls a field, 26 fields, took most of a minute)."""
    assert len(values) == len(expected), where
    missing = np.array([e is None for e in expected], dtype=bool)
    got_none = np.array([v is None for v in values], dtype=bool)
    if (wrong := np.nonzero(missing != got_none)[0]).size:
        i = int(wrong[0])
        raise AssertionError((*where, i, values[i], expected[i]))
    v = np.array([0.0 if m else x for x, m in zip(values, missing, strict=True)], dtype=float)
    e = np.array([0.0 if m else x for x, m in zip(expected, missing, strict=True)], dtype=float)
    with np.errstate(invalid="ignore"):
        ok = (v == e) | (np.abs(v - e) <= np.maximum(1e-12 * np.abs(e), 1e-12))
    if (wrong := np.nonzero(~ok)[0]).size:
        i = int(wrong[0])
        raise AssertionError((*where, i, values[i], expected[i]))


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_a_19_s_run_as_mcap_and_csv(server: Server, tmp_path: Path):
    admin, run_id = _completed_run(server)
    reference = admin.get(f"/api/runs/{run_id}/telemetry").json()["columns"]  # type: ignore[attr-defined]
    n = len(reference["tick"])
    assert n >= 0.999 * RUN_S * 1000

    response = admin.get(f"/api/runs/{run_id}/telemetry", params={"format": "mcap"})  # type: ignore[attr-defined]
    assert response.status_code == 200 and response.headers["content-type"] == "application/x-mcap"
    data = response.content
    assert data[:8] == MCAP_MAGIC and data[-8:] == MCAP_MAGIC
    path = tmp_path / f"run-{run_id}.mcap"
    path.write_bytes(data)

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {ch.topic: ch for ch in summary.channels.values()}
        assert set(topics) == {*SIGNAL_GROUPS, EVENTS_TOPIC}
        for channel in topics.values():
            assert channel.message_encoding == "json"
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        per_topic: dict[str, list[dict]] = {topic: [] for topic in topics}
        stamps: dict[str, list[int]] = {topic: [] for topic in topics}
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            per_topic[channel.topic].append(json.loads(message.data))
            stamps[channel.topic].append(message.log_time)

    for topic, (_name, fields) in SIGNAL_GROUPS.items():
        got = per_topic[topic]
        assert len(got) == n, topic
        assert [m["tick"] for m in got] == reference["tick"]
        if STATE_NAME in fields:  # derived, not a column of the JSON export: the name of each state
            assert [m[STATE_NAME] for m in got] == [state_name(v) for v in reference["state"]]
        for field in ("t_s", *(f for f in fields if f != STATE_NAME)):
            _assert_close([m[field] for m in got], reference[field], (topic, field))
        # stamped with each sample's wall clock, in ns
        late = np.abs(np.asarray(stamps[topic]) / 1e9 - np.asarray(reference["wall_s"], dtype=float))
        assert late.shape == (n,) and late.max() < 1e-6, (topic, late.max())

    kinds = [e["kind"] for e in per_topic[EVENTS_TOPIC]]
    assert "run_started" in kinds and "gain_change" in kinds
    change = next(e for e in per_topic[EVENTS_TOPIC] if e["kind"] == "gain_change")
    assert change["data"]["changes"]["k_p"]["new"] == 6.0 and 7.0 < change["t_s"] < 10.0

    # CSV: ISO 8601 UTC and Unix seconds to the microsecond, t_s from the run's start
    text = admin.get(f"/api/runs/{run_id}/telemetry", params={"format": "csv", "every": 100}).text  # type: ignore[attr-defined]
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == math.ceil(n / 100)
    for row in (rows[0], rows[-1]):
        when = datetime.fromisoformat(row["time_utc"].replace("Z", "+00:00"))
        assert when.tzinfo == UTC
        assert when.timestamp() == pytest.approx(float(row["wall_s"]), abs=2e-6)
        assert len(row["wall_s"].split(".")[1]) == 6
    assert float(rows[0]["t_s"]) == pytest.approx(0.0, abs=0.01)
    assert float(rows[-1]["t_s"]) == pytest.approx(RUN_S, abs=0.2)
