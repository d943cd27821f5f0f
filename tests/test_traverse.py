"""The paper's scenario end to end in lockstep: the figures the core issue asks for (on the
paper's network at its three orientations), and the other differentials on short ones."""

from __future__ import annotations

import pytest

from sim_plant import PAPER_ROBOT

pytestmark = pytest.mark.slow
V = PAPER_ROBOT.nominal_track_speed_mm_s


@pytest.mark.parametrize("mu", [0.0, 30.0, 60.0])
def test_paper_figures(paper_reports, mu):
    report = paper_reports[mu]
    assert report["outcome"] == "completed"
    for row in report["sections"]:
        if not row["steady"]:
            continue
        if row["kind"] == "bend":
            assert row["ape_max_percent"] <= 1.0, row
        else:
            for v in row["mean_track_speed_mm_s"].values():
                assert abs(v - V) / V * 100.0 <= 0.5, row
    assert abs(report["traverse_time_s"] - 56.17) / 56.17 * 100.0 <= 1.0
    assert report["theory_traverse_time_s"] == pytest.approx(56.17, abs=0.01)
    steady = [r["steady"] for r in report["sections"]]
    assert steady == [True, True, True, True, False]  # the final 150 mm is never filled


def test_report_keys(paper_reports):
    report = paper_reports[0.0]
    for key in ("scenario", "orientation_deg", "differential", "seed", "traverse_time_s",
                "theory_traverse_time_s", "travel_mm", "sections", "bus", "wall_time_s",
                "real_time_factor"):
        assert key in report
    row = report["sections"][1]
    for key in ("name", "kind", "t_start_s", "t_end_s", "length_mm", "mean_track_speed_mm_s",
                "theory_track_speed_mm_s", "steady", "ape_percent", "max_abs_slip",
                "mean_compression_mm"):
        assert key in row
    assert set(report["bus"]) >= {"frames", "frames_per_s", "load_percent_500k"}
    assert report["bus"]["load_percent_500k"] <= 30.0


def test_bend_compression_grows_by_about_1_5_mm(paper_reports):
    u_bend = paper_reports[0.0]["sections"][3]
    mean = sum(u_bend["mean_compression_mm"].values()) / 3.0
    assert mean - PAPER_ROBOT.spring_preload_mm == pytest.approx(1.5, abs=0.15)


def bend_slips(report):
    return [max(r["max_abs_slip"].values()) for r in report["sections"]
            if r["kind"] == "bend" and r["steady"]]


def test_locked_drive_slips_ten_times_more_in_bends(short_run, locked_short_report):
    """Against the three-output drive on the same network (the short one: one bend is
    enough)."""
    three = max(bend_slips(short_run.result.report.to_json()))
    assert max(bend_slips(locked_short_report)) >= 10.0 * three


def test_cascade_slips_most_on_its_half_torque_output(cascade_climb_report):
    """On a climb (tests/data/climb.toml): the weight loads the tracks, and the output
    with half the torque slips most in the bend."""
    rows = [r for r in cascade_climb_report["sections"] if r["kind"] == "bend" and r["steady"]]
    assert rows
    for row in rows:
        slip = row["max_abs_slip"]
        assert slip["A"] > 1.5 * max(slip["B"], slip["C"]), row
