"""Same seed, same bytes and the same report (the library and the command line alike);
another seed changes only the noise."""

from __future__ import annotations

import json

import pytest

#: The report's wall-clock figures, the only ones that differ between runs.
WALL = {"wall_time_s", "real_time_factor"}


def _steady(report):
    return json.dumps({k: v for k, v in report.items() if k not in WALL}, sort_keys=True)


def test_same_seed_same_log_and_report(short_run, cli_short_run):
    """``inpipe run`` of seed 1 and ``run_lockstep`` of seed 1 in the same process."""
    assert cli_short_run.status == 0, cli_short_run.err
    assert (cli_short_run.folder / "r.log").read_bytes() == short_run.log.read_bytes()
    cli_report = json.loads((cli_short_run.folder / "r.json").read_text())
    assert _steady(cli_report) == _steady(short_run.result.report.to_json())


def test_other_seed_differs_only_in_noise(short_run, short_seed2):
    other, other_log = short_seed2
    first = short_run.result.report.to_json()
    assert other_log != short_run.log.read_bytes()
    assert first["traverse_time_s"] == pytest.approx(other["traverse_time_s"], abs=0.05)
    for s1, s2 in zip(first["sections"], other["sections"], strict=True):
        for track in "ABC":
            assert s1["mean_track_speed_mm_s"][track] == pytest.approx(
                s2["mean_track_speed_mm_s"][track], rel=2e-3)
