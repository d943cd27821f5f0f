"""Same seed, same bytes; another seed changes only the noise."""

from __future__ import annotations

import pytest

from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario


def run(short_network, tmp_path, seed, name):
    log = tmp_path / f"{name}.log"
    result = run_lockstep(Scenario(network=short_network, seed=seed), log_path=log)
    return result, log.read_bytes()


def test_same_seed_same_log(short_network, tmp_path):
    r1, log1 = run(short_network, tmp_path, 7, "a")
    r2, log2 = run(short_network, tmp_path, 7, "b")
    assert log1 == log2
    drop = {"wall_time_s", "real_time_factor"}
    assert {k: v for k, v in r1.report.to_json().items() if k not in drop} == \
        {k: v for k, v in r2.report.to_json().items() if k not in drop}


def test_other_seed_differs_only_in_noise(short_network, tmp_path):
    r1, log1 = run(short_network, tmp_path, 7, "a")
    r2, log2 = run(short_network, tmp_path, 8, "b")
    assert log1 != log2
    assert r1.report.traverse_time_s == pytest.approx(r2.report.traverse_time_s,
                                                         abs=0.05)
    for s1, s2 in zip(r1.report.to_json()["sections"], r2.report.to_json()["sections"],
                      strict=True):
        for track in "ABC":
            assert s1["mean_track_speed_mm_s"][track] == pytest.approx(
                s2["mean_track_speed_mm_s"][track], rel=2e-3)
