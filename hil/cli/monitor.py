"""``inpipe monitor``: watch a live bus, decoded with the DBC; never transmits.

The bus is put in listen-only (python-can ``BusState.PASSIVE``) where the interface
supports it; where it does not (socketcan sets listen-only with ``ip link ... listen-only
on``), the command still only receives and says so once on stderr.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, TextIO

import can

from dbc import Codec, load_codec
from hil.buses import open_bus
from hil.cli.decode import format_decoded
from hil.cli.options import bitrate
from hil.recorder import open_log
from inpipe.errors import ConfigError, FrameError


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "monitor", help="decode a live bus with the DBC (listen-only, never transmits)",
        description="Print every frame of a live bus decoded with the DBC, optionally "
                    "recording it with python-can's writers. Opens the bus listen-only "
                    "where the interface supports it and never transmits.")
    parser.add_argument("--interface", default=None,
                        help="python-can interface (default: python-can's configuration)")
    parser.add_argument("--channel", default=None, help="python-can channel")
    parser.add_argument("--bitrate", type=bitrate, default=None, help="bit rate in bit/s")
    parser.add_argument("--log", type=Path, metavar="FILE",
                        help="also record the bus (.log candump, .asc, .blf)")
    parser.add_argument("--count", type=int, default=None, help="stop after N frames")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds of wall time")
    parser.set_defaults(func=_do_monitor)


def listen_only(bus: can.BusABC) -> bool:
    """Ask the interface for listen-only; False where it cannot do that."""
    try:
        bus.state = can.BusState.PASSIVE
    except (NotImplementedError, can.CanError, AttributeError):
        return False
    return True


def monitor(bus: can.BusABC, codec: Codec, out: TextIO, *, count: int | None = None,
            duration_s: float | None = None, log: can.Listener | None = None) -> int:
    """Receive and print frames until ``count`` or ``duration_s``; returns frames seen.
    Frames the DBC does not know (or that fail their E2E check) are printed raw with
    the reason; nothing is ever sent."""
    seen = 0
    deadline = None if duration_s is None else time.monotonic() + duration_s
    while count is None or seen < count:
        timeout = 0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic()))
        msg = bus.recv(timeout=timeout)
        if msg is None:
            if deadline is not None and time.monotonic() >= deadline:
                break
            continue
        seen += 1
        if log is not None:
            log.on_message_received(msg)
        try:
            print(format_decoded(msg, codec.decode(msg), codec), file=out)
        except FrameError as err:
            print(f"{msg.timestamp:.6f} 0x{msg.arbitration_id:X}#{bytes(msg.data).hex()} "
                  f"({err})", file=out)
    return seen


def _do_monitor(args: argparse.Namespace) -> int:
    if args.count is not None and args.count <= 0:
        raise ConfigError(f"--count must be positive, got {args.count}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration must be positive, got {args.duration}")
    log = open_log(args.log) if args.log is not None else None
    bus = open_bus(args.interface, args.channel, args.bitrate)
    try:
        if not listen_only(bus):
            print(f"inpipe monitor: {args.interface or 'this interface'} has no listen-only "
                  "mode here; receiving only", file=sys.stderr)
        seen = monitor(bus, load_codec(), sys.stdout, count=args.count,
                       duration_s=args.duration, log=log)
    except KeyboardInterrupt:
        seen = -1
    finally:
        bus.shutdown()
        if log is not None:
            log.stop()
    if seen >= 0:
        print(f"inpipe monitor: {seen} frame(s)", file=sys.stderr)
    return 0
