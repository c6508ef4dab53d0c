import math

import pytest

from app.rig import registers as r

MAP = r.RegisterMap()


def test_status_round_trip_scales_to_si_within_one_count():
    status = r.DeviceStatus(
        bits=r.StatusBit.READY,
        sample_count=0x0001_2345,
        angle_rad=math.radians(47.123),
        pressure_gauge_pa=612_345.0,
        valve_applied_v=-2.3456,
        watchdog_echo=65535,
        sample_period_s=0.0005,
    )
    words = MAP.encode_status(status)
    assert len(words) == r.STATUS_COUNT and all(0 <= w <= 0xFFFF for w in words)
    back = MAP.decode_status(words)
    assert back.bits == r.StatusBit.READY
    assert back.sample_count == 0x0001_2345
    assert words[r.SAMPLE_COUNT_HI] == 1 and words[r.SAMPLE_COUNT_LO] == 0x2345  # high word first
    assert math.degrees(back.angle_rad) == pytest.approx(47.12, abs=0.006)
    assert back.pressure_gauge_pa == pytest.approx(612_300.0, abs=50.0)
    assert back.valve_applied_v == pytest.approx(-2.346, abs=0.0006)
    assert back.watchdog_echo == 65535
    assert back.sample_period_s == pytest.approx(0.0005, abs=1e-9)


def test_negative_values_are_twos_complement_words():
    words = MAP.encode_status(r.DeviceStatus(r.StatusBit(0), 0, math.radians(-1.0), -500.0, -0.001, 0, 0.001))
    assert words[r.ANGLE] == 0x10000 - 100
    assert words[r.PRESSURE] == 0x10000 - 5
    assert words[r.VALVE_APPLIED] == 0xFFFF


def test_values_saturate_at_int16_instead_of_wrapping():
    words = MAP.encode_status(r.DeviceStatus(r.StatusBit(0), 0, math.radians(400.0), -1e9, 0.0, 0, 0.001))
    assert r.from_int16(words[r.ANGLE]) == 32767
    assert r.from_int16(words[r.PRESSURE]) == -32768


def test_command_is_clipped_to_the_valve_range_and_nan_is_the_closed_centre():
    assert MAP.encode_command(1.2344, 7, 0) == [1234, 7, 0]
    assert MAP.encode_command(-7.0, 70000, 1) == [0x10000 - 5000, 70000 & 0xFFFF, 1]
    assert MAP.encode_command(math.nan, 1, 0)[r.VALVE_CMD] == 0
    assert MAP.encode_command(math.inf, 1, 0)[r.VALVE_CMD] == 0
    u, wd, ctl = MAP.decode_command([0x10000 - 250, 9, 1])
    assert u == pytest.approx(-0.25, abs=1e-9) and wd == 9 and ctl == 1


def test_a_map_with_overlapping_blocks_or_bad_scales_is_refused():
    with pytest.raises(ValueError, match="overlap"):
        r.RegisterMap(command_base=102, status_base=100)
    with pytest.raises(ValueError, match="positive"):
        r.RegisterMap(angle_rad_per_count=0.0)
    r.RegisterMap(command_base=r.STATUS_COUNT, status_base=0)  # adjacent is fine


def test_the_payload_register_scales_and_says_when_the_device_cannot_tell():
    base = r.DeviceStatus(r.StatusBit.READY, 1, 0.1, 2e5, 0.0, 1, 0.0005)
    assert base.payload_kg is None
    assert MAP.encode_status(base)[r.PAYLOAD] == r.PAYLOAD_NONE
    assert MAP.decode_status(MAP.encode_status(base)).payload_kg is None
    for kg in (0.0, 23.0, 44.99, 45.0):
        words = MAP.encode_status(r.DeviceStatus(r.StatusBit.READY, 1, 0.1, 2e5, 0.0, 1, 0.0005, kg))
        assert MAP.decode_status(words).payload_kg == pytest.approx(kg, abs=0.005)
