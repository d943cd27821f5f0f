"""The fault campaign on the short network: the four required plans end as they must
(``inpipe faults ...``: ``faults_campaign`` in tests/conftest.py)."""

from __future__ import annotations

import json

import pytest

from hil.faults.campaign import COLUMNS, mean_ape

pytestmark = pytest.mark.slow

@pytest.fixture
def rows(faults_campaign):
    status, out, err, rows = faults_campaign
    assert status == 0, err
    assert "drop5-flip1" in out and "outcome" in out
    return {r["plan"]: r for r in rows}


def test_rows_have_the_columns(rows):
    for row in rows.values():
        assert set(COLUMNS) <= set(row)
        assert row["outcome"] in ("completed", "safe_stop", "failed")


def test_drop_and_flip_completes_without_corruption(rows, short_run):
    """Against the same run (seed 1) on a clean bus: the session's short run."""
    row = rows["drop5-flip1"]
    assert row["outcome"] == "completed"
    assert row["corrupted_accepted"] == 0
    assert row["injected"] > 0 and row["rejected"] > 0
    assert row["time_to_safe_state_s"] is None
    assert row["ape_percent"] <= 2 * max(mean_ape(short_run.result.report) or 0.0, 0.05)


@pytest.mark.parametrize(("plan", "fault", "bound"), [
    ("host-silence", "HOST_TIMEOUT", 0.1 + 0.02),
    ("sensor-silence", "SENSOR_TIMEOUT", 0.2),
    ("babbling", "BABBLING", 0.1),
])
def test_silence_and_babble_stop_in_time(rows, plan, fault, bound):
    row = rows[plan]
    assert row["outcome"] == "safe_stop" and row["fault"] == fault
    assert row["corrupted_accepted"] == 0
    assert 0.0 <= row["time_to_safe_state_s"] <= bound + 1e-9
    if plan == "host-silence":
        assert row["since_last_host_command_s"] <= 0.1 + 0.02 + 1e-9


def test_run_with_faults_option(cli_fault_run):
    report = json.loads((cli_fault_run.folder / "r.json").read_text())
    assert cli_fault_run.status == 3  # not completed: the firmware stopped safely
    assert report["outcome"] == "safe_stop"
    assert report["faults"]["final_fault"] == "HOST_TIMEOUT"
