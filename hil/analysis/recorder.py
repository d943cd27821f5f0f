"""Where every frame of a run goes: the log writer, and the report collectors.

Each frame is decoded once, here, and the decoded frame is handed to every sink with the
message (as ``can.Notifier`` hands one message to every listener).

Frames are stamped with simulated time by the clock owner (the plant node) before they
get here, so a log written here is the same bytes for the same seed (hil.analysis.logfiles).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

import can

from dbc import Codec, Decoded, load_codec
from hil.analysis.logfiles import LOG_CHANNEL, LogWriter
from inpipe.errors import FrameError

__all__ = ["LOG_CHANNEL", "DecodingListener", "FrameSink", "Recorder", "open_log"]


class FrameSink(Protocol):
    def on_frame(self, msg: can.Message, decoded: Decoded | None) -> None:
        """``decoded`` is None for a frame the codec refuses (not ours, not intact)."""


def decode_or_none(codec: Codec, msg: can.Message) -> Decoded | None:
    try:
        return codec.decode(msg)
    except FrameError:
        return None


class DecodingListener(can.Listener):
    """A frame sink that can also stand alone as a ``can.Listener`` (it then decodes what
    it is given itself)."""

    codec: Codec

    def on_frame(self, msg: can.Message, decoded: Decoded | None) -> None:
        raise NotImplementedError

    def on_message_received(self, msg: can.Message) -> None:
        self.on_frame(msg, decode_or_none(self.codec, msg))


def open_log(path: Path) -> LogWriter:
    """A run's log writer, format by suffix (see :mod:`hil.analysis.logfiles`)."""
    return LogWriter(path)


class Recorder:
    """Fans each stamped frame out to its sinks (log writer, report collector...)."""

    def __init__(self, sinks: list[FrameSink], log: LogWriter | None = None,
                 codec: Codec | None = None) -> None:
        self.sinks = sinks
        self.codec = codec or load_codec()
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
        if self.log is not None:
            self.log.flush_due()  # the partial file stays fresh through a quiet spell

    def record(self, msg: can.Message) -> None:
        if self._held is not None:
            self._held.append(msg)
            return
        self.frames += 1
        if self.log is not None:
            self.log.on_message_received(msg)
        decoded = decode_or_none(self.codec, msg)
        for sink in self.sinks:
            sink.on_frame(msg, decoded)

    def close(self) -> None:
        """Finish the log (of a run that ended, or was interrupted): it replaces the file
        at its path."""
        if self._held is not None:
            self.flush()
            self._held = None
        if self.log is not None:
            log, self.log = self.log, None
            log.stop()

    @contextmanager
    def recording(self) -> Iterator[None]:
        """The block that runs a recorded run: an error drops the log (:meth:`abort`); an
        interrupt that arrives as an exception (a second Ctrl-C, see
        hil.runners.interrupt) keeps what was recorded (:meth:`close`)."""
        try:
            yield
        except KeyboardInterrupt:
            self.close()
            raise
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        """Drop the log of a failed run: an existing file at its path stays as it was."""
        if self.log is not None:
            log, self.log = self.log, None
            log.discard()
