"""A study's results: ``DIR/results.parquet`` and ``DIR/results.csv``, one row per case.

Both files are rewritten whole, atomically (a temporary file in DIR, then ``os.replace``),
each time a case finishes, so an interrupted study keeps every finished row and a reader
never sees half a file. Rows already in DIR are kept, whichever study wrote them; a case
whose key has a row is not run again.
"""

from __future__ import annotations

import os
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

    def _read(self) -> pd.DataFrame:
        parquet, csv = self.folder / PARQUET, self.folder / CSV
        try:
            if parquet.is_file():
                return pd.read_parquet(parquet)
            if csv.is_file():
                return pd.read_csv(csv)
        except Exception as err:  # pyarrow and pandas raise several kinds
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            name = parquet if parquet.is_file() else csv
            raise ConfigError(f"{name}: cannot read earlier results ({first}); move the "
                              "file away to start afresh") from None
        return pd.DataFrame()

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

    def add(self, row: dict[str, Any]) -> None:
        self._new.append(row)
        self.write()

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

    def write(self) -> None:
        frame = self.frame()
        _atomic(self.folder / PARQUET, lambda p: frame.to_parquet(p, index=False))
        _atomic(self.folder / CSV, lambda p: frame.to_csv(p, index=False))


def _atomic(path: Path, write: Callable[[Path], Any]) -> None:
    # a fresh name that ``write`` creates itself, so the file gets the umask's mode
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
