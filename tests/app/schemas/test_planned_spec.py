"""A planned trajectory's limits have floors: the fuzzer found a preview at 1e-6 deg/s whose plan, sampled
whole to check it, asked for a 254-GiB array (a 500)."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

from app.schemas.motion import PlannedSpec


@pytest.mark.parametrize(
    ("field", "value"),
    [("max_rate_deg_s", 1e-6), ("max_rate_deg_s", 0.0), ("max_accel_deg_s2", 1e-9), ("max_jerk_deg_s3", 1e-9)],
)
def test_a_limit_below_its_floor_is_refused_naming_it(field: str, value: float) -> None:
    with pytest.raises(ValidationError) as caught:
        PlannedSpec(payload_kg=10.0, **{field: value})
    assert caught.value.errors()[0]["loc"] == (field,)


def test_the_slowest_plan_allowed_is_a_bounded_motion() -> None:
    slowest = PlannedSpec(
        payload_kg=10.0,
        rest_angle_deg=0.0,
        hold_angle_deg=100.0,
        rest_s=600.0,
        hold_s=600.0,
        final_rest_s=600.0,
        max_rate_deg_s=0.5,
        max_accel_deg_s2=1.0,
        max_jerk_deg_s3=1.0,
    )
    # three 600-s rests and two 100-deg moves at 0.5 deg/s (200 s each, plus the ramps to that rate)
    assert slowest.to_pamcore().duration_s == pytest.approx(1800.0 + 2 * 200.0, abs=5.0)
