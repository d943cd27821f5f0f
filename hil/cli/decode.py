"""``inpipe decode LOG``: decode a bus log frame by frame with the project's DBC.

Any format python-can reads (hil.analysis.logfiles): candump ``.log`` (and ``.log.gz``) is read
line by line, so a corrupt or truncated line is reported with its line number; the
others through ``can.LogReader``, reported by frame number. A frame that fails decoding
(unknown ID, wrong length, bad E2E CRC or alive counter) is reported on stderr and
decoding goes on; the exit status is 1 when any frame was bad. Values are printed with
their choice names and units; times in seconds from the log's first frame. An empty
log, or one with no frame of the DBC at all (another bus's log), is a one-line error.
"""

from __future__ import annotations

import argparse
import gzip
import re
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import can

from dbc import Codec, Decoded
from hil.analysis.logfiles import log_format, read_frames, supported_suffixes
from inpipe.errors import ConfigError, FrameError

#: ``(1.234567) channel 1AB#0011223344 [R|T]`` (classic frames; ``#R`` is a remote frame;
#: python-can appends the direction, R received or T transmitted).
_LINE = re.compile(r"^\((?P<ts>[0-9]+(?:\.[0-9]*)?)\)\s+(?P<chan>\S+)\s+"
                   r"(?P<id>[0-9A-Fa-f]{1,8})#(?P<data>[0-9A-Fa-f]*|R[0-9]?)(?:\s+[RT])?$")
#: Bad frames held back until the first good one (a foreign log is then one line).
_HELD_ERRORS = 1000


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "decode", help="decode a bus log (any python-can format) with the DBC",
        description="Decode every frame of a bus log with the DBC: signal values with "
                    "their choice names and units, E2E-checked. Bad frames are reported "
                    "with their line (candump) or frame number and skipped. Formats: "
                    f"{supported_suffixes()}.")
    parser.add_argument("log", type=Path, help="bus log file")
    parser.add_argument("--dbc", type=Path, default=None, help="DBC file (default: ours)")
    parser.set_defaults(func=_do_decode)


def parse_line(text: str) -> can.Message:
    """One candump line to a frame; ValueError says what is wrong with it."""
    m = _LINE.match(text.strip())
    if m is None:
        raise ValueError("not a candump line '(time) channel ID#DATA'")
    ident, data = m["id"], m["data"]
    if len(ident) not in (3, 8):
        raise ValueError(f"ID {ident!r} must have 3 (standard) or 8 (extended) hex digits")
    remote = data.startswith("R")
    if not remote and len(data) % 2:
        raise ValueError("odd number of hex digits in the data (truncated?)")
    payload = b"" if remote else bytes.fromhex(data)
    if len(payload) > 8:
        raise ValueError(f"{len(payload)} data bytes in a classic frame")
    return can.Message(timestamp=float(m["ts"]), arbitration_id=int(ident, 16),
                       is_extended_id=len(ident) == 8, is_remote_frame=remote,
                       data=payload, channel=m["chan"])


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


def _do_decode(args: argparse.Namespace) -> int:
    path: Path = args.log
    log_format(path)
    if not path.is_file():
        raise ConfigError(f"{path}: log file not found")
    codec = Codec(args.dbc) if args.dbc is not None else Codec()
    errors = _Errors()
    frames = good = 0
    t0: float | None = None
    for where, entry in _entries(path):
        frames += 1
        if isinstance(entry, str):
            errors.add(f"{where}: {entry}")
            continue
        t0 = entry.timestamp if t0 is None else t0
        try:
            decoded = codec.decode(entry)
        except FrameError as err:
            errors.add(f"{where}: {err}")
            continue
        good += 1
        errors.release()
        print(format_decoded(entry, decoded, codec, t0))
    if frames == 0:
        raise ConfigError(f"{path}: no frames (empty log)")
    if good == 0:
        raise ConfigError(f"{path}: none of its {frames} frame(s) decodes with "
                          f"{codec.path.name} (a log of another bus?)")
    if errors.count:
        print(f"inpipe decode: {errors.count} bad frame(s) in {path}", file=sys.stderr)
    return 1 if errors.count else 0
