"""Exports name the state (MCAP and CSV) and the MCAP carries the payload model and estimate as CSV does."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from app.control.shared.safety import State
from app.services.mcap_export import SIGNAL_GROUPS, mcap_pieces
from app.services.runs import _csv_pieces

NAMES = [
    "t_s",
    "tick",
    "wall_s",
    "state",
    "seq",
    "angle_deg",
    "angle_desired_deg",
    "rate_desired_deg_s",
    "pressure_kpa",
    "pressure_desired_kpa",
    "u_v",
    "u_feedforward_v",
    "u_feedback_v",
    "p_term_v",
    "i_term_v",
    "d_term_v",
    "payload_kg",
    "payload_model_kg",
    "payload_estimate_kg",
    "payload_estimate_sigma_kg",
    "payload_estimate_confidence",
    "period_error_ms",
    "exec_time_ms",
]
STATES = [State.RUNNING, State.RUNNING, State.HOLD, State.ESTOP]


def _rows() -> np.ndarray:
    rows = np.zeros((len(STATES), len(NAMES)))
    col = {n: i for i, n in enumerate(NAMES)}
    for k, st in enumerate(STATES):
        rows[k, col["t_s"]] = k * 0.001
        rows[k, col["tick"]] = 100 + k
        rows[k, col["wall_s"]] = 1.8e9 + k * 0.001
        rows[k, col["state"]] = int(st)
        rows[k, col["payload_kg"]] = 23.0
        rows[k, col["payload_model_kg"]] = 23.0 + k
        rows[k, col["payload_estimate_kg"]] = 20.0 + 0.5 * k
        rows[k, col["payload_estimate_sigma_kg"]] = 1.5
        rows[k, col["payload_estimate_confidence"]] = 0.25 * k
    return rows


def test_mcap_names_the_state_and_carries_the_payload_model_and_estimate(tmp_path: Path):
    run = {"id": 3, "controller": "ff+pid", "payload_kg": 23.0, "gains": {}}
    path = tmp_path / "run.mcap"
    path.write_bytes(b"".join(mcap_pieces(run, NAMES, _rows(), [], 0.001)))
    loop, payload = [], []
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            if channel.topic == "/pamlab/loop":
                loop.append(json.loads(message.data))
            elif channel.topic == "/pamlab/payload":
                payload.append(json.loads(message.data))
    assert [m["state_name"] for m in loop] == ["RUNNING", "RUNNING", "HOLD", "ESTOP"]
    assert [m["state"] for m in loop] == [1, 1, 2, 4]
    assert [m["payload_model_kg"] for m in payload] == [23.0, 24.0, 25.0, 26.0]
    assert [m["payload_estimate_kg"] for m in payload] == [20.0, 20.5, 21.0, 21.5]
    assert payload[3]["payload_estimate_confidence"] == 0.75 and payload[0]["payload_estimate_sigma_kg"] == 1.5
    # every column of the export is in some channel (the clock in all of them)
    carried = {f for _schema, fields in SIGNAL_GROUPS.values() for f in fields}
    assert set(NAMES) - carried == {"t_s", "tick", "wall_s"}


def test_csv_names_the_state_beside_its_number():
    text = "".join(_csv_pieces(NAMES, _rows()))
    rows = list(csv.DictReader(io.StringIO(text)))
    assert [r["state_name"] for r in rows] == ["RUNNING", "RUNNING", "HOLD", "ESTOP"]
    assert [r["state"] for r in rows] == ["1", "1", "2", "4"]
    header = text.splitlines()[0].split(",")
    assert header.index("state_name") == header.index("state") + 1
