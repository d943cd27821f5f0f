"""A study's result files: every finished row on disk at once, resumable after a kill."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from hil.sweep import store as store_module
from hil.sweep.store import CSV, PARQUET, ResultStore


def _row(n: int, **extra: object) -> dict[str, object]:
    return {"case_key": f"k{n}", "status": "ok", "error": None, "seed": n,
            "traverse_time_s": 10.0 + n / 3.0, **extra}


def test_rows_after_the_last_parquet_write_survive_a_kill(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(store_module, "PARQUET_EVERY_S", 1e9)  # only the first row's
    store = ResultStore(tmp_path)
    for n in range(4):
        store.add(_row(n))
    # killed here: no flush; the Parquet file has the first row, the CSV all four
    assert len(pd.read_parquet(tmp_path / PARQUET)) == 1
    assert list(pd.read_csv(tmp_path / CSV)["case_key"]) == ["k0", "k1", "k2", "k3"]

    again = ResultStore(tmp_path)
    assert again.keys == {"k0", "k1", "k2", "k3"}
    frame = again.frame().set_index("case_key")
    assert frame.loc["k2", "traverse_time_s"] == pytest.approx(10.0 + 2 / 3.0, abs=1e-12)
    again.add(_row(4))
    again.flush()
    assert len(pd.read_parquet(tmp_path / PARQUET)) == 5


def test_a_row_with_new_columns_rewrites_the_csv_and_flush_completes_the_parquet(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(store_module, "PARQUET_EVERY_S", 1e9)
    store = ResultStore(tmp_path)
    store.add(_row(0))
    store.add({"case_key": "bad", "status": "failed", "error": "ConfigError: no"})
    store.add(_row(1, **{"estimation.nees_mean": 0.5}))  # a column the header lacks
    csv = pd.read_csv(tmp_path / CSV)
    assert list(csv["case_key"]) == ["k0", "bad", "k1"]
    assert "estimation.nees_mean" in csv.columns
    assert csv.loc[2, "estimation.nees_mean"] == 0.5 and pd.isna(csv.loc[0,
                                                                          "estimation.nees_mean"])
    assert pd.isna(csv.loc[1, "seed"]) and csv.loc[1, "error"] == "ConfigError: no"
    store.flush()
    parquet = pd.read_parquet(tmp_path / PARQUET)
    assert list(parquet["case_key"]) == ["k0", "bad", "k1"]


def test_dropped_rows_leave_both_files(tmp_path: Path) -> None:
    store = ResultStore(tmp_path)
    store.add({"case_key": "bad", "status": "failed", "error": "x"})
    store.add(_row(0))
    store.drop({"bad"})
    store.add(_row(1))
    store.flush()
    for frame in (pd.read_csv(tmp_path / CSV), pd.read_parquet(tmp_path / PARQUET)):
        assert list(frame["case_key"]) == ["k0", "k1"]
