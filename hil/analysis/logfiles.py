"""Bus logs in every format python-can both writes and reads, reproducible for a seed.

The format comes from the suffix, as for ``can.Logger``: ``.log`` (candump), ``.asc``,
``.blf``, ``.csv``, ``.trc``, ``.db`` (SQLite), ``.mf4`` (ASAM MDF, through the ``mf4``
extra), and the text formats gzip-compressed (``.log.gz``, ``.asc.gz``...). A run's
frames carry simulated time; the log gets it shifted onto :data:`LOG_EPOCH_S`, so that
can-utils and Vector tools see a real start date, and every header date is that start,
not the wall clock: the same seed gives the same bytes (docs/log-time.md). A log is
recorded into ``<target>.partial`` (a candump log, flushed at least every half second)
and becomes the target only when the run ends or is interrupted; a failed run removes
it (docs/interrupted-runs.md).
"""

from __future__ import annotations

import copy
import gzip
import importlib.util
import io
import os
import time
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
from can.io.asc import ASCWriter
from can.io.canutils import CanutilsLogReader
from can.io.generic import TextIOMessageWriter
from can.io.logger import MESSAGE_WRITERS
from can.io.mf4 import MF4Writer
from can.io.player import MESSAGE_READERS
from can.io.sqlite import SqliteWriter
from can.io.trc import TRCWriter

from hil.outputs import check_writable, default_mode
from inpipe.errors import ConfigError
from inpipe.extras import install_hint

#: Start of every run's log: 2024-01-01 00:00:00 UTC (simulated time 0 of the run).
LOG_EPOCH_S = 1_704_067_200
#: Channel name written into logs (candump's interface column); fixed so that logs of
#: the same seed are identical whatever interface carried the run.
LOG_CHANNEL = "inpipe"
#: Formats python-can both writes and reads (``.txt`` it writes only).
FORMATS = tuple(sorted(set(MESSAGE_WRITERS) & set(MESSAGE_READERS)))
#: Formats that can be gzip-compressed (python-can's text writers).
GZ_FORMATS = tuple(s for s in FORMATS if issubclass(MESSAGE_WRITERS[s], TextIOMessageWriter))
#: Longest wait for python-can's SQLite writer thread to take the queued frames [s].
SQLITE_DRAIN_TIMEOUT_S = 60.0
#: Suffix of the file a log is recorded into until its run ends (:func:`partial_path`).
PARTIAL_SUFFIX = ".partial"
#: Longest wall time between two flushes of a recording's partial file [s]: a killed
#: run's partial file holds every frame recorded up to this long before the kill.
FLUSH_INTERVAL_S = 0.5
#: What the ``mf4`` format needs beyond python-can itself.
_MF4_HINT = f"install the mf4 extra: {install_hint('mf4')}"


def supported_suffixes() -> str:
    return ", ".join([*FORMATS, *(f"{s}.gz" for s in GZ_FORMATS)])


def format_name(fmt: str) -> str:
    """``candump`` for ``.log``, else the suffix without its dot."""
    return "candump" if fmt == ".log" else fmt.lstrip(".")


def log_format(path: Path) -> tuple[str, bool]:
    """The format suffix of ``path`` and whether it is gzip-compressed, or a one-line
    :class:`ConfigError` naming the formats there are."""
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == PARTIAL_SUFFIX:  # a recording's partial file
        return ".log", False
    compressed = bool(suffixes) and suffixes[-1] == ".gz"
    if compressed:
        suffixes.pop()
    fmt = suffixes[-1] if suffixes else ""
    if fmt not in FORMATS or (compressed and fmt not in GZ_FORMATS):
        raise ConfigError(f"{path}: log suffix must be one of {supported_suffixes()}")
    if fmt == ".mf4":
        _check_mf4(path)
    return fmt, compressed


def _check_mf4(path: Path) -> None:
    if importlib.util.find_spec("asammdf") is None:
        raise ConfigError(f"{path}: .mf4 logs need asammdf; {_MF4_HINT}")


class _DatedASCWriter(ASCWriter):
    """python-can's ASC writer with its ``date`` and ``Begin Triggerblock`` lines at the
    log's start in UTC (python-can writes the wall clock and the local time zone)."""

    def __init__(self, file: Any, start_s: float, **kwargs: Any) -> None:
        self._start = datetime.fromtimestamp(start_s, UTC).replace(tzinfo=None)
        super().__init__(file, **kwargs)

    def _format_header_datetime(self, dt: datetime) -> str:
        return str(super()._format_header_datetime(self._start))


class _DatedMF4Writer(MF4Writer):
    """python-can's MF4 writer with the header's start at the log's start (python-can
    takes the wall clock: asammdf then shows the frames years before or after it)."""

    def __init__(self, file: Any, start_s: float, **kwargs: Any) -> None:
        super().__init__(file, **kwargs)
        self._mdf.header.start_time = datetime.fromtimestamp(start_s, UTC)
        self.last_timestamp = self._start_time = start_s


def _writer(fmt: str, target: Path, compressed: bool, start_s: float,
            name: str) -> can.Listener:
    file: Any = str(target)
    if compressed:  # mtime 0 and no file name in the gzip header: reproducible bytes
        raw = open(target, "wb")  # noqa: SIM115  (owned by the writer, closed by stop())
        file = io.TextIOWrapper(gzip.GzipFile(filename="", mode="wb", fileobj=raw, mtime=0),
                                encoding="utf-8", newline="")
    if fmt == ".asc":
        return _DatedASCWriter(file, start_s)
    if fmt == ".mf4":
        return _DatedMF4Writer(file, start_s)
    writer = MESSAGE_WRITERS[fmt](file)
    if isinstance(writer, TRCWriter):
        writer.filepath = name  # python-can writes the absolute path into the header
    return writer


def partial_path(path: Path) -> Path:
    """The file a log of ``path`` is recorded into until the run ends: ``path`` plus
    ``.partial`` (``k.log`` -> ``k.log.partial``), a candump log whatever ``path``'s
    format (docs/interrupted-runs.md)."""
    return path.with_name(path.name + PARTIAL_SUFFIX)


def converting_path(path: Path) -> Path:
    """Where a log in another format than candump is written from its partial file at
    the end of the run, before it is moved over ``path`` (``k.blf`` -> ``k.partial.blf``:
    visible, of the target's format, so a leftover names itself)."""
    fmt, compressed = log_format(path)
    suffix = fmt + (".gz" if compressed else "")
    stem = path.name[: len(path.name) - len(suffix)]
    return path.with_name(f"{stem}{PARTIAL_SUFFIX}{suffix}")


class LogWriter(can.Listener):
    """A bus log of ``path`` (format by suffix) fed with copies of the frames, their
    timestamps plus ``epoch_s`` and their channel ``channel`` (None: as received).

    The frames go to :func:`partial_path` as a candump log, flushed at least every
    :data:`FLUSH_INTERVAL_S` of wall time (a killed run leaves a readable partial file
    holding all but its last moments). :meth:`stop` (the run ended or was interrupted)
    makes ``path`` from it: moved over ``path`` for a candump target, written in the
    target's format and moved over ``path`` for any other; :meth:`discard` (the run
    failed) removes it. ``path`` itself is replaced only by a complete file."""

    def __init__(self, path: Path, epoch_s: float = LOG_EPOCH_S,
                 channel: str | None = LOG_CHANNEL) -> None:
        fmt, compressed = log_format(path)
        check_writable(path, "log")
        self.path = path
        self.partial = partial_path(path)
        check_writable(self.partial, "log")
        self.epoch_s = epoch_s
        self.channel = channel
        #: The target is a plain candump log: the partial file becomes it as it is.
        self._direct = fmt == ".log" and not compressed
        self._fmt, self._compressed = fmt, compressed
        try:
            self._writer: can.Listener | None = _writer(".log", self.partial, False,
                                                        epoch_s, path.name)
        except (OSError, ValueError) as err:
            self.partial.unlink(missing_ok=True)
            raise ConfigError(f"{path}: cannot write log: {err}") from None
        self._flushed = time.monotonic()
        self.frames = 0

    def on_message_received(self, msg: can.Message) -> None:
        out = copy.copy(msg)
        out.timestamp = msg.timestamp + self.epoch_s
        if self.channel is not None:
            out.channel = self.channel
        if self._writer is None:
            raise ValueError(f"{self.path}: log already closed")
        self._writer.on_message_received(out)
        self.frames += 1
        self.flush_due()

    def flush_due(self) -> None:
        """Flush the partial file if the last flush is :data:`FLUSH_INTERVAL_S` ago
        (called with every frame, and by a recording loop that may go quiet)."""
        now = time.monotonic()
        if now - self._flushed >= FLUSH_INTERVAL_S:
            self.flush()

    def flush(self) -> None:
        """Hand what was written to the operating system (it survives the process; a
        power cut is another matter: no fsync)."""
        file = getattr(self._writer, "file", None)
        if file is not None:
            file.flush()
        self._flushed = time.monotonic()

    def _close(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.stop()

    def stop(self) -> None:
        """Finish the log and move it over ``path`` (converted to its format first)."""
        try:
            self._close()
            if self._direct:
                os.chmod(self.partial, default_mode())
                os.replace(self.partial, self.path)
                return
            self._convert()
        except BaseException:
            self.discard()
            raise
        self.partial.unlink(missing_ok=True)

    def _convert(self) -> None:
        """The partial candump log written again in the target's format, beside the
        target (:func:`converting_path`), then moved over it."""
        tmp = converting_path(self.path)
        writer = _writer(self._fmt, tmp, self._compressed, self.epoch_s, self.path.name)
        try:
            for msg in _candump_frames(self.partial):
                writer.on_message_received(msg)
            if isinstance(writer, SqliteWriter):
                _drain(writer)
        finally:
            writer.stop()
        os.chmod(tmp, default_mode())
        os.replace(tmp, self.path)

    def discard(self) -> None:
        """Drop the file: ``path`` stays as it was."""
        try:
            self._close()
        finally:
            self.partial.unlink(missing_ok=True)
            if not self._direct:
                converting_path(self.path).unlink(missing_ok=True)


def _drain(writer: SqliteWriter) -> None:
    """Wait until python-can's SQLite writer thread has taken every queued frame: its
    stop() drops what is still queued beyond the batch in hand (docs/log-formats.md)."""
    deadline = time.monotonic() + SQLITE_DRAIN_TIMEOUT_S
    while not writer.buffer.empty():
        if time.monotonic() > deadline:
            raise ConfigError(f"SQLite log writer stalled with frames still queued after "
                              f"{SQLITE_DRAIN_TIMEOUT_S:g} s")
        time.sleep(0.01)


def read_frames(path: Path) -> Iterator[can.Message]:
    """The frames of a log in any format python-can reads; a file that is missing, of
    an unknown format, truncated (.blf), or that python-can's reader cannot parse gives
    a one-line :class:`ConfigError` (raised by the iteration, so possibly after some
    frames)."""
    fmt, compressed = log_format(path)
    if not path.is_file():
        raise ConfigError(f"{path}: log file not found")
    if path.stat().st_size == 0:
        raise ConfigError(f"{path}: no frames (empty log)")
    reader_type = MESSAGE_READERS[fmt]
    try:
        source: Any = gzip.open(path, "rt") if compressed else str(path)  # noqa: SIM115
        if path.name.lower().endswith(PARTIAL_SUFFIX):
            source = _complete_lines(path)
        with reader_type(source) as reader:
            yield from reader
            declared = getattr(reader, "file_size", None)  # BLF header: the whole size
            if fmt == ".blf" and isinstance(declared, int) and \
                    path.stat().st_size < declared:
                raise ConfigError(f"{path}: truncated blf log ({path.stat().st_size} of "
                                  f"{declared} bytes)")
    except ConfigError:
        raise
    except Exception as err:  # python-can's readers raise many kinds on a foreign file
        raise ConfigError(f"{path}: not a readable {format_name(fmt)} log: "
                          f"{_first_line(err)}") from None


def _complete_lines(path: Path) -> io.StringIO:
    """A partial file's text up to its last newline: a run killed in the middle of a
    write may leave half a line at the end."""
    text = path.read_text(encoding="utf-8", errors="replace")
    return io.StringIO(text[: text.rfind("\n") + 1])


def _candump_frames(path: Path) -> Iterator[can.Message]:
    """The frames of a partial candump log as written (stamps and channels as they are)."""
    with CanutilsLogReader(_complete_lines(path)) as reader:
        yield from reader


def _first_line(err: BaseException) -> str:
    text = str(err).strip()
    return text.splitlines()[0] if text else type(err).__name__
