"""Studies run on the embedded Dask cluster: rows, resume after an interrupt, failed
cases, the summary (short network, few cases)."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from hil.cli import main
from hil.sweep.execute import run_study
from hil.sweep.study import load_study

SHORT = Path(__file__).parent / "data" / "short.toml"
#: Four cases: two real runs, two whose robot (1000 mm) is longer than the network.
STUDY = f"""
name = "resume"
metrics = ["traverse_time_s", "derived.bend_ape_percent"]
[base]
network = "{SHORT}"
[axes]
orientation = [0, 60]
"param.robot_length_mm" = [200, 1000]
"""


class Interrupt(KeyboardInterrupt):
    pass


@pytest.mark.slow
def test_interrupted_study_keeps_rows_and_recomputes_no_finished_case(
        tmp_path: Path, capsys) -> None:
    path = tmp_path / "resume.toml"
    path.write_text(STUDY)
    out = tmp_path / "out"
    study = load_study(str(path))

    def stop_after_first(done: int, total: int, row: object) -> None:
        if done >= 1:
            raise Interrupt

    with pytest.raises(Interrupt):
        run_study(study, out, workers=1, progress=stop_after_first)
    first = pd.read_parquet(out / "results.parquet")
    assert len(first) == 1
    assert len(pd.read_csv(out / "results.csv")) == 1

    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "-q"]) == 0
    printed = capsys.readouterr().out
    failing = 2 - int(first["status"].iloc[0] == "failed")
    assert f"4 cases, 3 computed ({failing} failed), 1 from earlier runs" in printed
    rows = pd.read_parquet(out / "results.parquet")
    assert len(rows) == 4 and rows["case_key"].is_unique
    kept = rows.set_index("case_key").loc[first["case_key"].iloc[0]]
    for column in first.columns.drop("case_key"):  # the row written before the interrupt
        a, b = first[column].iloc[0], kept[column]
        assert (pd.isna(a) and pd.isna(b)) or a == b, column

    failed = rows[rows["status"] == "failed"]
    assert set(failed["param.robot_length_mm"]) == {1000.0}
    assert all("not longer than the 1000 mm robot" in e for e in failed["error"])
    ok = rows[rows["status"] == "ok"]
    assert set(ok["outcome"]) == {"completed"}
    assert ok["dbc_sha256"].str.len().eq(64).all()
    assert (ok["params.mass_kg"] == 5.0).all()
    assert ok["sections.bend.ape_percent"].max() < 0.1
    assert ok["derived.bend_ape_percent"].notna().all()

    # a third run computes nothing (no cluster is started for it)
    assert main(["sweep", str(path), "--out", str(out), "--workers", "1", "-q"]) == 0
    assert "0 computed" in capsys.readouterr().out
    summary = (out / "summary.md").read_text()
    assert "## Failed cases" in summary and "not longer than the 1000 mm robot" in summary
    assert (out / "heatmap-traverse-time-s.png").stat().st_size > 0


def test_unreadable_results_are_refused_and_kept(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "results.parquet").write_bytes(b"not parquet")
    path = tmp_path / "resume.toml"
    path.write_text(STUDY)
    assert main(["sweep", str(path), "--out", str(out), "-q"]) == 1
    err = capsys.readouterr().err
    assert "cannot read earlier results" in err and len(err.strip().splitlines()) == 1
    assert (out / "results.parquet").read_bytes() == b"not parquet"
