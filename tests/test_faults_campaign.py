"""The fault campaign on the short network: the four required plans end as they must."""

from __future__ import annotations

import contextlib
import io
import json

import pytest

from firmware_model.config import FirmwareConfig
from hil.faults.campaign import COLUMNS, mean_ape
from tests.helpers import cli

pytestmark = pytest.mark.slow

#: Faults begin 1 s into the drive on the short network (after the calibration hold).
START_S = FirmwareConfig.calibration_hold_s + 1.0


@pytest.fixture(scope="module")
def rows(short_network, tmp_path_factory):
    out_file = tmp_path_factory.mktemp("campaign") / "rows.json"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = cli(["faults", "drop5-flip1", "host-silence", "sensor-silence",
                      "babbling", "--network", str(short_network), "--start", str(START_S),
                      "--seed", "1", "--json", str(out_file), "-q"])
    assert status == 0, err.getvalue()
    assert "drop5-flip1" in out.getvalue() and "outcome" in out.getvalue()
    return {r["plan"]: r for r in json.loads(out_file.read_text())}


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
