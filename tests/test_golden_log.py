"""The lockstep (``--clock sim``) log of a fixed seed, byte for byte against one recorded
before: tests/data/golden-short-seed1.log, written by ``inpipe run --network
tests/data/short.toml --seed 1 --log ...``. It was recorded before the firmware got its
time boundary and stayed identical across that change; a change that is meant to alter
the frames (the estimator's arithmetic, a new frame) re-records it and says so in its
commit. (tests/test_determinism.py shows that the command line writes the same bytes.)"""

from __future__ import annotations

from tests.helpers import DATA


def test_sim_clock_log_equals_golden(short_run):
    golden = (DATA / "golden-short-seed1.log").read_bytes()
    assert len(golden) > 100_000
    assert short_run.log.read_bytes() == golden
