"""A study's results: ``DIR/results.parquet`` and ``DIR/results.csv``, one row per case.

Each finished case's row reaches ``results.csv`` at once: appended as one line when its
columns are those of the file's header, else the file is rewritten whole. ``results.parquet``
is rewritten whole at most every :data:`PARQUET_EVERY_S` while cases finish and at the end
(:meth:`ResultStore.flush`, also on an interrupt). Whole files are written atomically (a
temporary file in DIR, then ``os.replace``), so a reader never sees half a file, and the
cost per row does not grow with the study (a study of hundreds of cases rewrote both files
per row before: docs/sweep.md). An interrupted study keeps every finished row: on
resume the Parquet file's rows are read, then the CSV's rows the Parquet file lacks. Rows
already in DIR are kept, whichever study wrote them; a case whose key has a row is not run
again.
"""

from __future__ import annotations

import math
import os
import time
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import pandas as pd

from inpipe.errors import ConfigError

PARQUET = "results.parquet"
CSV = "results.csv"
#: Leading columns, in this order; the rest follow in the order they first appear.
FIRST = ("case_key", "study", "status", "error")
#: The Parquet file is rewritten at most this often [s] while rows arrive.
PARQUET_EVERY_S = 5.0


class ResultStore:
    """The rows in ``folder``: those found there, then those added."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        if folder.exists() and not folder.is_dir():
            raise ConfigError(f"{folder}: not a folder")
        folder.mkdir(parents=True, exist_ok=True)
        if not os.access(folder, os.W_OK):
            raise ConfigError(f"{folder}: not writable")
        self._old = self._read()
        self._new: list[dict[str, Any]] = []
        #: results.csv's header as this store last wrote the whole file (None: not yet)
        self._csv_columns: list[str] | None = None
        self._parquet_at = -math.inf  # when results.parquet was last written (monotonic)
        self._parquet_rows = -1  # how many rows it then had

    def _read(self) -> pd.DataFrame:
        parquet, csv = self.folder / PARQUET, self.folder / CSV
        frames = []
        for name, read in ((parquet, pd.read_parquet), (csv, pd.read_csv)):
            if not name.is_file():
                continue
            try:
                frames.append(read(name))
            except Exception as err:  # pyarrow and pandas raise several kinds
                first = str(err).splitlines()[0] if str(err) else type(err).__name__
                raise ConfigError(f"{name}: cannot read earlier results ({first}); move "
                                  "the file away to start afresh") from None
        if not frames:
            return pd.DataFrame()
        if len(frames) == 2 and "case_key" in frames[0] and "case_key" in frames[1]:
            # the CSV's rows finished after the Parquet file was last written
            known = set(frames[0]["case_key"].astype(str))
            extra = frames[1][~frames[1]["case_key"].astype(str).isin(known)]
            if not extra.empty:
                return pd.concat([frames[0], extra], ignore_index=True)
        return frames[0]

    @property
    def keys(self) -> set[str]:
        old = set(self._old["case_key"].astype(str)) if "case_key" in self._old else set()
        return old | {str(r["case_key"]) for r in self._new}

    def failed_keys(self) -> set[str]:
        frame = self.frame()
        if frame.empty or "status" not in frame:
            return set()
        return set(frame.loc[frame["status"] == "failed", "case_key"].astype(str))

    def drop(self, keys: Iterable[str]) -> None:
        """Forget the rows of ``keys`` (a failed case to be run again); the files keep
        them until the next row is written."""
        drop = set(keys)
        if "case_key" in self._old:
            self._old = self._old[~self._old["case_key"].astype(str).isin(drop)]
        self._new = [r for r in self._new if str(r["case_key"]) not in drop]
        self._csv_columns = None  # the CSV on disk still has them: rewrite it whole
        self._parquet_rows = -1

    def add(self, row: dict[str, Any]) -> None:
        """Keep ``row``: in the CSV at once, in the Parquet file within
        :data:`PARQUET_EVERY_S` (or at :meth:`flush`)."""
        self._new.append(row)
        whole = None if self._append_csv(row) else self.frame()
        if whole is not None:
            self._write_csv(whole)
        if time.monotonic() - self._parquet_at >= PARQUET_EVERY_S:
            self._write_parquet(self.frame() if whole is None else whole)

    def flush(self) -> None:
        """The Parquet file with every row, if it lacks some (the CSV has them all)."""
        frame = self.frame()
        if len(frame) != self._parquet_rows:
            self._write_parquet(frame)

    def frame(self) -> pd.DataFrame:
        new = pd.DataFrame(self._new)
        if self._old.empty:
            frame = new
        elif new.empty:
            frame = self._old
        else:
            frame = pd.concat([self._old, new], ignore_index=True)
        if frame.empty:
            return frame
        lead = [c for c in FIRST if c in frame.columns]
        return frame[lead + [c for c in frame.columns if c not in lead]]

    def _write_parquet(self, frame: pd.DataFrame) -> None:
        _atomic(self.folder / PARQUET, lambda p: frame.to_parquet(p, index=False))
        self._parquet_at = time.monotonic()
        self._parquet_rows = len(frame)

    def _write_csv(self, frame: pd.DataFrame) -> None:
        _atomic(self.folder / CSV, lambda p: frame.to_csv(p, index=False))
        self._csv_columns = [str(c) for c in frame.columns]

    def _append_csv(self, row: dict[str, Any]) -> bool:
        """``row`` appended to the CSV as one line, if the file's header has every one of
        its columns; False if the file must be rewritten instead."""
        columns = self._csv_columns
        if columns is None or not set(row) <= set(columns):
            return False
        line = pd.DataFrame([row], columns=columns).to_csv(index=False, header=False)
        with open(self.folder / CSV, "a", encoding="utf-8", newline="") as out:
            out.write(line)  # one write of one line: a reader sees the row or not
        return True


def _atomic(path: Path, write: Callable[[Path], Any]) -> None:
    # a fresh name that ``write`` creates itself, so the file gets the umask's mode
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
