"""Where every frame of a run goes: python-can's log writers, and the report collector.

Frames are stamped with simulated time by the clock owner (the plant node) before they
get here, so a log written here is the same bytes for the same seed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Protocol

import can

from inpipe.errors import ConfigError

LOG_SUFFIXES = (".log", ".asc", ".blf")
#: Channel name written into logs (candump's interface column); fixed so that logs of
#: the same seed are identical whatever interface carried the run.
LOG_CHANNEL = "inpipe"


class FrameSink(Protocol):
    def on_message_received(self, msg: can.Message) -> None: ...


def open_log(path: Path) -> can.Listener:
    """A python-can writer chosen by suffix (.log candump, .asc, .blf)."""
    if path.suffix.lower() not in LOG_SUFFIXES:
        raise ConfigError(f"{path}: log suffix must be one of {', '.join(LOG_SUFFIXES)}")
    if path.parent and not path.parent.is_dir():
        raise ConfigError(f"{path}: folder {path.parent} does not exist")
    try:
        with open(path, "ab"):
            pass
        return can.Logger(str(path))
    except OSError as err:
        raise ConfigError(f"{path}: cannot write log: {err.strerror}") from None


class Recorder:
    """Fans each stamped frame out to its sinks (log writer, report collector...)."""

    def __init__(self, sinks: list[FrameSink], log: can.Listener | None = None) -> None:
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
        msg.channel = LOG_CHANNEL
        if self.log is not None:
            self.log.on_message_received(msg)
        for sink in self.sinks:
            sink.on_message_received(msg)

    def close(self) -> None:
        if self._held is not None:
            self.flush()
            self._held = None
        if self.log is not None:
            self.log.stop()
            self.log = None
