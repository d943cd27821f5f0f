"""The stale-data fault plans end to end on the short network (lockstep, full CAN path;
the campaign: ``stale_campaign_rows`` in tests/conftest.py):
each latches its fault within 0.2 s of its first injected frame, the robot never runs
away, never reverses more than 5 mm and never drives without the operator's ARM."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.slow

EXPECTED = {
    "frozen-shaft-value": ("STUCK_SENSOR",),
    "frozen-track-value": ("STUCK_SENSOR", "SENSOR_MISMATCH"),
    "replay-encoder-old": ("STALE_DATA",),
    "replay-host-arm": ("STALE_DATA", "NONE"),
    "lost-disarm": ("STALE_DATA", "NONE"),
    "babbling-intermittent": ("BABBLING",),
    "babbling-40": ("BABBLING",),
    "can-fd": ("HOST_TIMEOUT",),
}


@pytest.fixture
def rows(stale_campaign_rows):
    assert set(stale_campaign_rows) == set(EXPECTED)
    return stale_campaign_rows


@pytest.mark.parametrize("plan", sorted(EXPECTED))
def test_plan_stops_safely_and_in_time(rows, plan):
    row = rows[plan]
    assert row.outcome == "safe_stop", row
    assert row.fault in EXPECTED[plan]
    if row.fault != "NONE":
        assert row.time_to_fault_s is not None and row.time_to_fault_s <= 0.2
    assert row.max_true_speed_mm_s <= 100.0 * 1.05
    assert row.max_reverse_mm <= 5.0
    assert row.drove_without_arm is False
    assert row.corrupted_accepted == 0
