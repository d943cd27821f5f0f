"""A study on a separately started ``dask scheduler`` and two ``dask worker`` processes
(loopback only, a free port) gives the same rows as on the embedded cluster."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from hil.sweep.case import WALL_CLOCK
from hil.sweep.execute import run_study
from hil.sweep.study import load_study
from tests.helpers import TINY

DASK = Path(sys.executable).with_name("dask")
START_TIMEOUT_S = 90.0


def _wait_for(predicate, what: str, procs: list[subprocess.Popen[bytes]]) -> None:
    deadline = time.monotonic() + START_TIMEOUT_S
    while not predicate():
        dead = [str(p.args) for p in procs if p.poll() is not None]
        if dead:
            raise AssertionError(f"{dead[0]} exited while waiting for {what}")
        if time.monotonic() > deadline:
            raise AssertionError(f"no {what} within {START_TIMEOUT_S} s")
        time.sleep(0.2)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for proc in reversed(procs):  # workers first, then the scheduler
        proc.terminate()
    for proc in reversed(procs):
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


@pytest.mark.slow
def test_external_cluster_gives_the_embedded_rows(tmp_path: Path) -> None:
    from distributed import Client

    study_file = tmp_path / "s.toml"
    study_file.write_text(f'name = "ext"\n[base]\nnetwork = "{TINY}"\n[axes]\n'
                          'orientation = [0, 45]\n')  # the tiny network: cheap cases
    study = load_study(str(study_file))
    info = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []
    log = (tmp_path / "dask.log").open("wb")
    try:
        procs.append(subprocess.Popen(
            [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(info)], stdout=log, stderr=log, cwd=tmp_path))
        _wait_for(lambda: info.is_file() and info.stat().st_size > 0, "scheduler file", procs)
        address = json.loads(info.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for name in ("w1", "w2"):
            procs.append(subprocess.Popen(
                [str(DASK), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                 "--nworkers", "1", "--no-dashboard", "--name", name, "--death-timeout", "60"],
                stdout=log, stderr=log, cwd=tmp_path))
        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        external = run_study(study, tmp_path / "external", scheduler=address)
        assert external.computed == 2 and external.workers == 2
    finally:
        _stop(procs)
        log.close()
    embedded = run_study(study, tmp_path / "embedded", workers=1)
    assert embedded.computed == 2

    def rows(folder: str) -> pd.DataFrame:
        frame = pd.read_parquet(tmp_path / folder / "results.parquet")
        return frame.drop(columns=list(WALL_CLOCK)).sort_values("case_key") \
            .reset_index(drop=True)

    ext, emb = rows("external"), rows("embedded")
    assert (ext["status"] == "ok").all()
    pd.testing.assert_frame_equal(ext, emb)
