"""The estimator in the lockstep run: report section, odometer option, slip detection on
a short oily pipe, and offline replay of the log giving the same estimates."""

from __future__ import annotations

import dataclasses

import pytest

from dbc import load_codec
from hil.analysis.estimation import estimation_metrics
from hil.analysis.replay import read_log, replay_frames
from hil.analysis.series import SeriesSetup
from hil.runners.lockstep import run_lockstep
from hil.scenario import RunResult, Scenario
from hil.wiring import estimator_config_for, firmware_config_from
from sim_plant import PAPER_ROBOT, load_network
from tests.conftest import DATA
from tests.helpers import cli, estimation_figures


@pytest.fixture(scope="module")
def oil_run() -> RunResult:
    return run_lockstep(Scenario(network=DATA / "oil-short.toml"))


def test_report_has_estimation_section(short_run):
    est = short_run[0].report.to_json()["estimation"]
    for key in ("slip_rmse", "slip_max_abs_error", "detection_latency_s", "false_alarms",
                "distance_error_percent", "naive_distance_error_percent", "odometer_wheel",
                "nees_mean"):
        assert key in est, key
    assert est["odometer_wheel"] is True
    assert set(est["slip_rmse"]) == {"A", "B", "C"}
    assert max(est["slip_rmse"].values()) < 0.01
    assert est["false_alarms"] == 0
    assert abs(est["distance_error_percent"]) < 1.0
    assert 0.2 < est["nees_mean"] < 5.0


def test_every_estimate_frame_is_sent_each_cycle(short_run):
    result = short_run[0]
    by_name = result.report.to_json()["bus"]["by_message"]
    cycles = by_name["SIM_Sync"]
    for name in ("FW_SlipEstimate", "FW_SlipStd", "FW_OdometryEstimate", "FW_BendEstimate",
                 "FW_MapEstimate", "FW_MapEvent", "PLANT_Odometer"):
        assert by_name[name] == cycles, name


def test_without_odometer_common_mode_is_reported_not_observable():
    result = run_lockstep(Scenario(network=DATA / "short.toml", odometer=False))
    est = estimation_figures(result.report)
    assert est.odometer_wheel is False
    assert "PLANT_Odometer" not in result.report.bus.by_message
    assert est.common_mode_observable_fraction < 0.5
    assert max(est.slip_valid_fraction.values()) < 0.5


def test_oil_patch_track_a_flagged_others_not(oil_run):
    est = estimation_figures(oil_run.report)
    latency, true_a, rmse_a = est.detection_latency_s, est.max_true_abs_slip["A"], \
        est.slip_rmse["A"]
    assert true_a is not None and true_a > 0.1
    assert latency["A"] is not None
    assert latency["A"] <= 0.1
    assert latency["B"] is None and latency["C"] is None
    assert est.false_alarms == 0
    assert rmse_a is not None and rmse_a < 0.02
    error, naive = est.distance_error_percent, est.naive_distance_error_percent
    assert error is not None and naive is not None and abs(error) * 3 < abs(naive)


def _replay(log, differential="three_output"):
    codec = load_codec()
    network = load_network(DATA / "short.toml")
    estimator = estimator_config_for(PAPER_ROBOT, network, differential)
    return replay_frames(read_log(log),
                         firmware_config_from(PAPER_ROBOT, codec, differential,
                                              estimator=estimator),
                         SeriesSetup.for_run(network, PAPER_ROBOT,
                                             PAPER_ROBOT.nominal_track_speed_mm_s), codec)


def test_replay_gives_the_same_estimates(short_run):
    result, log = short_run
    replay = _replay(log)
    # the four estimate frames and, with the pipe map, FW_MapEstimate and FW_MapEvent
    assert len(replay.live) == 6 * result.report.to_json()["bus"]["by_message"]["SIM_Sync"]
    assert replay.identical
    metrics = estimation_metrics(replay.collector)
    assert metrics == result.report.estimation


def test_replay_with_another_calibration_differs(short_run):
    replay = _replay(short_run[1], differential="cascade")
    assert not replay.identical and replay.mismatches() > 0


def test_replay_command(short_run, capsys):
    status = cli(["replay", str(short_run[1]), "--network", str(DATA / "short.toml")])
    out = capsys.readouterr()
    assert status == 0, out.err
    assert "identical" in out.out and "slip RMSE" in out.out


def test_scenario_default_keeps_the_odometer():
    assert Scenario().odometer is True
    assert dataclasses.replace(Scenario(), odometer=False).odometer is False
