"""The lockstep (``--clock sim``) log of a fixed seed, byte for byte against one recorded
before: tests/data/golden-short-seed1.log, written by ``inpipe run --network
tests/data/short.toml --seed 1 --log ...``. It was recorded before the firmware got its
time boundary and stayed identical across that change; a change that is meant to alter
the frames (the estimator's arithmetic, a new frame) re-records it and says so in its
commit."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.cli import main

DATA = Path(__file__).with_name("data")


@pytest.mark.slow
def test_sim_clock_log_equals_golden(tmp_path, capsys):
    log = tmp_path / "run.log"
    rc = main(["run", "--network", str(DATA / "short.toml"), "--seed", "1", "--log",
               str(log), "-q"])
    capsys.readouterr()
    assert rc == 0
    golden = (DATA / "golden-short-seed1.log").read_bytes()
    assert len(golden) > 100_000
    assert log.read_bytes() == golden
