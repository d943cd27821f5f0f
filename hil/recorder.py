"""Where every frame of a run goes: the log writer, and the report collectors.

Frames are stamped with simulated time by the clock owner (the plant node) before they
get here, so a log written here is the same bytes for the same seed (hil.logfiles).
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

import can

from hil.logfiles import LOG_CHANNEL, LogWriter

__all__ = ["LOG_CHANNEL", "FrameSink", "Recorder", "open_log"]


class FrameSink(Protocol):
    def on_message_received(self, msg: can.Message) -> None: ...


def open_log(path: Path) -> LogWriter:
    """A run's log writer, format by suffix (see :mod:`hil.logfiles`)."""
    return LogWriter(path)


class Recorder:
    """Fans each stamped frame out to its sinks (log writer, report collector...)."""

    def __init__(self, sinks: list[FrameSink], log: LogWriter | None = None) -> None:
        self.sinks = sinks
        self.log = log
        self.frames = 0

    def record(self, msg: can.Message) -> None:
        self.frames += 1
        if self.log is not None:
            self.log.on_message_received(msg)
        for sink in self.sinks:
            sink.on_message_received(msg)

    def close(self) -> None:
        """Finish the log: it replaces the file at its path."""
        if self.log is not None:
            log, self.log = self.log, None
            log.stop()

    def abort(self) -> None:
        """Drop the log of a failed run: an existing file at its path stays as it was."""
        if self.log is not None:
            log, self.log = self.log, None
            log.discard()
