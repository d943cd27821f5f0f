"""``inpipe decode LOG``: decode a candump log line by line with the project's DBC.

A corrupt or truncated line (or a frame that fails decoding: unknown ID, wrong length,
bad E2E CRC) is reported on stderr with its line number and decoding goes on; the exit
status is 1 when any line was bad.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can

from dbc import Codec, Decoded
from inpipe.errors import ConfigError, FrameError

#: ``(1.234567) channel 1AB#0011223344 [R|T]`` (classic frames; ``#R`` is a remote frame;
#: python-can appends the direction, R received or T transmitted).
_LINE = re.compile(r"^\((?P<ts>[0-9]+(?:\.[0-9]*)?)\)\s+(?P<chan>\S+)\s+"
                   r"(?P<id>[0-9A-Fa-f]{1,8})#(?P<data>[0-9A-Fa-f]*|R[0-9]?)(?:\s+[RT])?$")


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "decode", help="decode a candump (.log) bus log with the DBC",
        description="Decode every frame of a candump-format log (as written by "
                    "'inpipe run --log FILE.log'); bad lines are reported with their "
                    "line number and skipped.")
    parser.add_argument("log", type=Path, help="candump log file (.log)")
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


def decode_lines(lines: Iterator[str], codec: Codec) -> Iterator[tuple[int, str, bool]]:
    """(line number, text, ok) for each non-empty line."""
    for number, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            msg = parse_line(raw)
            d = codec.decode(msg)
        except (ValueError, FrameError) as err:
            yield number, str(err), False
            continue
        yield number, format_decoded(msg, d), True


def format_decoded(msg: can.Message, d: Decoded) -> str:
    """``time NAME Signal=value ...``, one line per frame."""
    signals = " ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in d.signals.items())
    return f"{msg.timestamp:.6f} {d.name} {signals}"


def _do_decode(args: argparse.Namespace) -> int:
    path: Path = args.log
    if path.suffix.lower() != ".log":
        raise ConfigError(f"{path}: only candump .log files are decoded line by line")
    if not path.is_file():
        raise ConfigError(f"{path}: log file not found")
    codec = Codec(args.dbc) if args.dbc is not None else Codec()
    bad = 0
    with path.open(encoding="utf-8", errors="replace") as lines:
        for number, text, ok in decode_lines(iter(lines), codec):
            if ok:
                print(text)
            else:
                bad += 1
                print(f"{path}:{number}: {text}", file=sys.stderr)
    if bad:
        print(f"inpipe decode: {bad} bad line(s) in {path}", file=sys.stderr)
    return 1 if bad else 0
