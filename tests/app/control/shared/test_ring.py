import numpy as np

from app.control.shared.ring import FIELDS, Heartbeat, TelemetryRing


def test_reader_gets_every_row_in_order_and_counts_what_it_lost():
    ring = TelemetryRing(slots=8, create=True)
    reader = TelemetryRing(ring.name)
    try:
        for i in range(5):
            ring.write(np.full(len(FIELDS), float(i)))
        batch = reader.read_new()
        assert batch.rows[:, 0].tolist() == [0, 1, 2, 3, 4] and batch.dropped == 0
        for i in range(5, 25):  # the reader falls more than a ring behind
            ring.write(np.full(len(FIELDS), float(i)))
        batch = reader.read_new()
        assert batch.rows[:, 0].tolist() == list(range(17, 25)) and batch.dropped == 12
        assert reader.read_new().rows.shape == (0, len(FIELDS))
    finally:
        reader.close()
        ring.close(unlink=True)


def test_heartbeat_is_shared():
    beat = Heartbeat(create=True)
    other = Heartbeat(beat.name)
    try:
        beat.beat(123.5)
        assert other.last() == 123.5
    finally:
        other.close()
        beat.close(unlink=True)
