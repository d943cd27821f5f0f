"""``inpipe decode LOG``: decode a bus log frame by frame with the project's DBC.

Every format is read by python-can's own readers (hil.analysis.logfiles). A candump
``.log`` (and ``.log.gz``) is handed to python-can's ``CanutilsLogReader`` one line at a
time, so that a corrupt or truncated line is reported with its line number and reading
goes on; the other formats are reported by frame number.

What a bus carries besides our frames is shown and counted, not an error: another node's
frames (IDs the DBC does not have, 11- or 29-bit) raw, error frames and remote frames
named as such; CAN FD frames decode where the DBC defines the message as FD. The exit
status is 1 when a frame of ours does not decode (bad E2E CRC or alive counter, wrong
length, an FD frame of a classic message) or a line is not a frame at all; with
``--strict`` also when anything but our frames is in the log. Values are printed with
their choice names and units, times in seconds from the log's first frame. An empty log,
or one with no frame of the DBC at all (another bus's log), is a one-line error.
"""

from __future__ import annotations

import argparse
import gzip
import io
import sys
from collections import Counter
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import can
from can.io.canutils import CanutilsLogReader

from dbc import Codec, Decoded
from hil.analysis.logfiles import log_format, read_frames, supported_suffixes
from inpipe.errors import ConfigError, FrameError

#: Bad frames held back until the first good one (a foreign log is then one line).
_HELD_ERRORS = 1000
#: Other nodes' frames held back likewise (then printed: a log of another bus is one
#: line if it has no more than these).
_HELD_OTHERS = 100_000
#: Data bytes a CAN FD frame may carry (ISO 11898-1: the DLC codes 9 to 15 above 8).
FD_LENGTHS = frozenset((*range(9), 12, 16, 20, 24, 32, 48, 64))


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "decode", help="decode a bus log (any python-can format) with the DBC",
        description="Decode every frame of a bus log with the DBC: signal values with "
                    "their choice names and units, E2E-checked. Other nodes' frames are "
                    "shown raw and counted, error and remote frames named. Frames of ours "
                    "that do not decode are reported with their line (candump) or frame "
                    "number; they make the exit status 1. Formats: "
                    f"{supported_suffixes()}.")
    parser.add_argument("log", type=Path, help="bus log file")
    parser.add_argument("--dbc", type=Path, default=None, help="DBC file (default: ours)")
    parser.add_argument("--strict", action="store_true",
                        help="any frame that is not ours (another node's, an error or a "
                             "remote frame) is an error too: exit status 1")
    parser.set_defaults(func=_do_decode)


def parse_line(text: str) -> can.Message:
    """One candump line to a frame, read by python-can's ``CanutilsLogReader``;
    ValueError says what is wrong with it (not a line python-can reads, or a frame that
    cannot be: too long for its kind, an odd number of data digits, an 11-bit ID above
    0x7FF)."""
    if not text.strip():
        raise ValueError("empty line")
    try:
        frames = list(CanutilsLogReader(io.StringIO(text.strip() + "\n")))
    except (ValueError, IndexError):  # python-can's parse fails on the line's fields
        raise ValueError("not a candump line '(time) channel ID#DATA'") from None
    if len(frames) != 1:
        raise ValueError("not a candump line '(time) channel ID#DATA'")
    msg: can.Message = frames[0]
    if msg.is_error_frame:
        return msg
    if not msg.is_remote_frame and len(msg.data) != msg.dlc:
        raise ValueError("odd number of hex digits in the data (truncated?)")
    if not msg.is_extended_id and msg.arbitration_id > 0x7FF:
        raise ValueError(f"11-bit ID 0x{msg.arbitration_id:X} above 0x7FF")
    if msg.is_fd and len(msg.data) not in FD_LENGTHS:
        raise ValueError(f"{len(msg.data)} data bytes: not a CAN FD frame length")
    if not msg.is_fd and len(msg.data) > 8:
        raise ValueError(f"{len(msg.data)} data bytes in a classic frame")
    return msg


#: (where, frame or the reason it is not one)
Entry = tuple[str, can.Message | str]


def _candump_entries(lines: Iterable[str], name: str) -> Iterator[Entry]:
    for number, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            yield f"{name}:{number}", parse_line(raw)
        except ValueError as err:
            yield f"{name}:{number}", str(err)


def _entries(path: Path) -> Iterator[Entry]:
    fmt, compressed = log_format(path)
    if not path.is_file():
        raise ConfigError(f"{path}: log file not found")
    if fmt != ".log":
        for number, msg in enumerate(read_frames(path), 1):
            yield f"{path} frame {number}", msg
        return
    try:
        opener = gzip.open if compressed else open
        with opener(path, "rt", encoding="utf-8", errors="replace") as stream:
            yield from _candump_entries(stream, str(path))
    except (OSError, EOFError) as err:  # a .gz that is not gzip, or cut short
        raise ConfigError(f"{path}: not a readable log: {err}") from None


def format_decoded(msg: can.Message, d: Decoded, codec: Codec, t0: float = 0.0) -> str:
    """``time NAME Signal=value unit, ...``, one line per frame; choice names where the
    DBC names a value."""
    parts = ", ".join(codec.signal_text(d.name, sig, v) for sig, v in d.signals.items())
    return f"{msg.timestamp - t0:.6f} {d.name} {parts}"


def frame_id_text(msg: can.Message) -> str:
    """candump's way: three hex digits for an 11-bit ID, eight for a 29-bit one."""
    return f"{msg.arbitration_id:08X}" if msg.is_extended_id else f"{msg.arbitration_id:03X}"


def kind_of(msg: can.Message) -> str:
    """What a frame that is not one of ours is: ``error frame``, ``remote frame`` or
    ``other node`` (a data frame of an ID the DBC does not have)."""
    if msg.is_error_frame:
        return "error frame"
    return "remote frame" if msg.is_remote_frame else "other node"


def format_raw(msg: can.Message, t0: float = 0.0) -> str:
    """A frame that is not ours, as it was on the bus: ``time ERROR_FRAME``, ``time
    REMOTE ID [dlc]`` or ``time ID [n] hex bytes`` (``FD``/``BRS`` marked)."""
    t = f"{msg.timestamp - t0:.6f}"
    if msg.is_error_frame:
        return f"{t} ERROR_FRAME"
    if msg.is_remote_frame:
        return f"{t} REMOTE {frame_id_text(msg)} [{msg.dlc}]"
    flags = "".join(f" {flag}" for flag, on in (("FD", msg.is_fd), ("BRS", msg.bitrate_switch),
                                                ("ESI", msg.error_state_indicator)) if on)
    data = " ".join(f"{b:02X}" for b in msg.data)
    return f"{t} {frame_id_text(msg)}{flags} [{len(msg.data)}] {data}".rstrip()


class _Errors:
    """Bad frames on stderr; held back until the first good frame, so that a log with
    none (a foreign log) gives one line, not one per frame."""

    def __init__(self) -> None:
        self.count = 0
        self.held: list[str] = []
        self.flowing = False

    def add(self, text: str) -> None:
        self.count += 1
        if self.flowing:
            print(text, file=sys.stderr)
        elif len(self.held) < _HELD_ERRORS:
            self.held.append(text)

    def release(self) -> None:
        if not self.flowing:
            self.flowing = True
            for text in self.held:
                print(text, file=sys.stderr)
            if self.count > len(self.held):
                print(f"... and {self.count - len(self.held)} more bad frame(s)",
                      file=sys.stderr)
            self.held.clear()


class _Tally:
    """What is not ours: counts by kind, and the other nodes' IDs."""

    def __init__(self) -> None:
        self.kinds: Counter[str] = Counter()
        self.ids: Counter[str] = Counter()

    def add(self, msg: can.Message) -> None:
        kind = kind_of(msg)
        self.kinds[kind] += 1
        if kind == "other node":
            self.ids[frame_id_text(msg)] += 1

    def text(self) -> str:
        parts = []
        for kind in ("other node", "remote frame", "error frame"):
            n = self.kinds[kind]
            if not n:
                continue
            if kind == "other node":
                ids = ", ".join(f"{i} x{c}" for i, c in sorted(self.ids.items()))
                parts.append(f"{n} other nodes' frame(s) (IDs {ids})")
            else:
                parts.append(f"{n} {kind}(s)")
        return "; ".join(parts)


class _Decoding:
    """One log's decoding: each entry printed or reported as it comes, the counts."""

    def __init__(self, codec: Codec, strict: bool) -> None:
        self.codec = codec
        self.strict = strict
        self.errors = _Errors()
        self.others = _Tally()
        self.frames = self.good = 0
        self.t0: float | None = None
        self.held: list[str] | None = []  # other nodes' lines until the first of ours

    def add(self, where: str, entry: can.Message | str) -> None:
        self.frames += 1
        if isinstance(entry, str):
            self.errors.add(f"{where}: {entry}")
            return
        self.t0 = entry.timestamp if self.t0 is None else self.t0
        if not self.codec.knows(entry) or entry.is_remote_frame:
            self._other(where, entry)
            return
        try:
            decoded = self.codec.decode(entry)
        except FrameError as err:
            self.errors.add(f"{where}: {err}")
            return
        self.good += 1
        self.errors.release()
        if self.held:
            print("\n".join(self.held))
        self.held = None
        print(format_decoded(entry, decoded, self.codec, self.t0 or 0.0))

    def _other(self, where: str, msg: can.Message) -> None:
        self.others.add(msg)
        line = format_raw(msg, self.t0 or 0.0)
        if self.strict:
            self.errors.add(f"{where}: {kind_of(msg)} (--strict): {line}")
        elif self.held is None:
            print(line)
        else:
            self.held.append(line)
            if len(self.held) >= _HELD_OTHERS:
                print("\n".join(self.held))
                self.held = None

    def finish(self, path: Path) -> int:
        """The closing lines on stderr and the exit status (or a one-line error)."""
        if self.frames == 0:
            raise ConfigError(f"{path}: no frames (empty log)")
        name = self.codec.path.name
        if self.good == 0:
            raise ConfigError(f"{path}: none of its {self.frames} frame(s) decodes with "
                              f"{name} (a log of another bus?)")
        if self.others.kinds:
            print(f"inpipe decode: {self.good} frame(s) of {name} decoded; not ours: "
                  f"{self.others.text()}", file=sys.stderr)
        if self.errors.count:
            print(f"inpipe decode: {self.errors.count} bad frame(s) in {path}",
                  file=sys.stderr)
        return 1 if self.errors.count else 0


def _do_decode(args: argparse.Namespace) -> int:
    path: Path = args.log
    log_format(path)
    if not path.is_file():
        raise ConfigError(f"{path}: log file not found")
    run = _Decoding(Codec(args.dbc) if args.dbc is not None else Codec(), args.strict)
    for where, entry in _entries(path):
        run.add(where, entry)
    return run.finish(path)
