"""Where every frame of a run goes: the log writer, and the report collectors.

Frames are stamped with simulated time by the clock owner (the plant node) before they
get here, so a log written here is the same bytes for the same seed (hil.analysis.logfiles).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Protocol

import can

from hil.analysis.logfiles import LOG_CHANNEL, LogWriter

__all__ = ["LOG_CHANNEL", "FrameSink", "Recorder", "open_log"]


class FrameSink(Protocol):
    def on_message_received(self, msg: can.Message) -> None: ...


def open_log(path: Path) -> LogWriter:
    """A run's log writer, format by suffix (see :mod:`hil.analysis.logfiles`)."""
    return LogWriter(path)


class Recorder:
    """Fans each stamped frame out to its sinks (log writer, report collector...)."""

    def __init__(self, sinks: list[FrameSink], log: LogWriter | None = None) -> None:
        self.sinks = sinks
        self.log = log
        self.frames = 0
        #: Frames held back by :meth:`hold` until :meth:`flush` (None: record at once).
        self._held: list[can.Message] | None = None

    def hold(self) -> None:
        """Hold frames back until :meth:`flush` (a real-time loop records in its slack
        time, not while another node waits for the processor)."""
        if self._held is None:
            self._held = []

    def flush(self, before: float = math.inf) -> None:
        """Record the held frames stamped before ``before`` in the order of their stamps
        (later ones stay held: a frame still on its way may belong before them)."""
        held, self._held = self._held, None
        if held is None:
            return
        held.sort(key=lambda m: m.timestamp)
        due = sum(1 for m in held if m.timestamp < before)
        for msg in held[:due]:
            self.record(msg)
        self._held = held[due:]

    def record(self, msg: can.Message) -> None:
        if self._held is not None:
            self._held.append(msg)
            return
        self.frames += 1
        if self.log is not None:
            self.log.on_message_received(msg)
        for sink in self.sinks:
            sink.on_message_received(msg)

    def close(self) -> None:
        """Finish the log: it replaces the file at its path."""
        if self._held is not None:
            self.flush()
            self._held = None
        if self.log is not None:
            log, self.log = self.log, None
            log.stop()

    def abort(self) -> None:
        """Drop the log of a failed run: an existing file at its path stays as it was."""
        if self.log is not None:
            log, self.log = self.log, None
            log.discard()
