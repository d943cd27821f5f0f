"""``inpipe monitor``: watch a live bus, decoded with the DBC; never transmits.

By default a live table, one row per message (latest values with units, rate, age, E2E
errors; :mod:`hil.analysis.monitor`), redrawn a few times a second with rich; ``--lines`` prints
one line per frame instead. ``--message`` and ``--node`` keep only some messages.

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
from hil.analysis.logfiles import LogWriter, supported_suffixes
from hil.analysis.monitor import EVERYTHING, MessageFilter, MonitorTable
from hil.buses import channel_name, describe_bus, open_bus
from hil.cli.decode import format_decoded
from hil.cli.options import bitrate
from hil.outputs import check_writable
from hil.runners.interrupt import handle_signals
from inpipe.errors import ConfigError, FrameError

#: Redraws of the table per second.
REFRESH_HZ = 4.0


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "monitor", help="watch a live bus decoded with the DBC (listen-only, never "
                        "transmits)",
        description="Show a live bus decoded with the DBC: a table with one row per "
                    "message (latest values with units, frames, rate, age, E2E errors), "
                    "or one line per frame with --lines; optionally recording it. Opens "
                    "the bus listen-only where the interface supports it and never "
                    "transmits.")
    parser.add_argument("--interface", default=None,
                        help="python-can interface (default: python-can's configuration)")
    parser.add_argument("--channel", default=None, help="python-can channel")
    parser.add_argument("--bitrate", type=bitrate, default=None, help="bit rate in bit/s")
    parser.add_argument("--message", action="append", default=[], metavar="NAME",
                        help="show only this message (repeatable)")
    parser.add_argument("--node", action="append", default=[], metavar="NODE",
                        help="show only the messages this node sends, e.g. FW (repeatable)")
    parser.add_argument("--lines", action="store_true",
                        help="one line per frame (time from the first frame) instead of "
                             "the table")
    parser.add_argument("--log", type=Path, metavar="FILE",
                        help=f"also record the bus ({supported_suffixes()})")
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


class _Receiver:
    """Frames from the bus until ``count`` frames were taken or ``duration_s`` passed."""

    def __init__(self, bus: can.BusABC, count: int | None, duration_s: float | None,
                 log: can.Listener | None) -> None:
        self.bus, self.count, self.log = bus, count, log
        self.deadline = None if duration_s is None else time.monotonic() + duration_s
        self.seen = 0

    def done(self) -> bool:
        return (self.count is not None and self.seen >= self.count) or \
            (self.deadline is not None and time.monotonic() >= self.deadline)

    def next(self, timeout_s: float) -> can.Message | None:
        if self.deadline is not None:
            timeout_s = max(0.0, min(timeout_s, self.deadline - time.monotonic()))
        msg = self.bus.recv(timeout=timeout_s)
        if msg is not None:
            self.seen += 1
            if self.log is not None:
                self.log.on_message_received(msg)
        return msg


def monitor(bus: can.BusABC, codec: Codec, out: TextIO, *, count: int | None = None,
            duration_s: float | None = None, log: can.Listener | None = None,
            keep: MessageFilter = EVERYTHING) -> int:
    """Line mode: print each frame the filter keeps until ``count`` frames were received
    or ``duration_s`` passed; returns the frames received. Frames the DBC does not know
    (or that fail their E2E check) are printed raw with the reason; nothing is sent."""
    receiver = _Receiver(bus, count, duration_s, log)
    t0: float | None = None
    while not receiver.done():
        msg = receiver.next(0.2)
        if msg is None or not keep.keeps(codec, msg.arbitration_id):
            continue
        t0 = msg.timestamp if t0 is None else t0
        try:
            print(format_decoded(msg, codec.decode(msg), codec, t0), file=out)
        except FrameError as err:
            print(f"{msg.timestamp - t0:.6f} 0x{msg.arbitration_id:X}#"
                  f"{bytes(msg.data).hex().upper()} ({err})", file=out)
    return receiver.seen


def render(table: MonitorTable, now_s: float) -> Any:
    """The rich table of ``table``'s rows."""
    from rich.table import Table

    view = Table(title=f"inpipe monitor: {table.frames} frame(s)", expand=True,
                 title_justify="left")
    for header, justify in (("message", "left"), ("ID", "right"), ("from", "left"),
                            ("frames", "right"), ("rate [1/s]", "right"),
                            ("age [s]", "right"), ("E2E err", "right")):
        view.add_column(header, justify=justify, no_wrap=True,  # type: ignore[arg-type]
                        min_width=len(header))
    view.add_column("latest values", ratio=1, min_width=30, overflow="fold")
    for row in table.seen():
        age = row.age_s(now_s)
        errors = str(row.e2e_errors) if not row.e2e_errors else \
            f"[red]{row.e2e_errors}[/] {row.last_error}"
        view.add_row(row.name, f"0x{row.frame_id:03X}", row.sender, str(row.count),
                     f"{row.rate_hz(now_s):.1f}", "-" if age is None else f"{age:.1f}",
                     errors, row.values)
    return view


def monitor_table(bus: can.BusABC, codec: Codec, console: Any, *, count: int | None = None,
                  duration_s: float | None = None, log: can.Listener | None = None,
                  keep: MessageFilter = EVERYTHING) -> MonitorTable:
    """Table mode: the live table on ``console`` (a rich Console) until ``count`` frames
    or ``duration_s``; returns the final table."""
    from rich.live import Live

    table = MonitorTable(codec, keep)
    receiver = _Receiver(bus, count, duration_s, log)
    next_draw = 0.0
    with Live(render(table, time.monotonic()), console=console, auto_refresh=False,
              transient=False) as live:
        while not receiver.done():
            msg = receiver.next(1.0 / REFRESH_HZ)
            now = time.monotonic()
            if msg is not None:
                table.update(msg, now)
            if now >= next_draw:
                live.update(render(table, now), refresh=True)
                next_draw = now + 1.0 / REFRESH_HZ
        live.update(render(table, time.monotonic()), refresh=True)
    return table


def _check_limits(args: argparse.Namespace) -> None:
    if args.count is not None and args.count <= 0:
        raise ConfigError(f"--count must be positive, got {args.count}")
    if args.duration is not None and not args.duration > 0:
        raise ConfigError(f"--duration must be positive, got {args.duration}")


def _do_monitor(args: argparse.Namespace) -> int:
    _check_limits(args)
    codec = load_codec()
    keep = MessageFilter.from_options(codec, args.message, args.node)
    if args.log is not None:
        check_writable(args.log, "log")
    log = LogWriter(args.log, epoch_s=0.0, channel=None) if args.log is not None else None
    try:
        bus = open_bus(args.interface, args.channel, args.bitrate)
    except BaseException:
        if log is not None:
            log.discard()
        raise
    if log is not None:  # frames without a channel (udp_multicast, virtual): the bus's
        log.channel = channel_name(bus, args.channel)
    seen = -1
    with handle_signals(polled=False):  # SIGTERM ends it as Ctrl-C does: log kept
        try:
            print(f"inpipe monitor: listening on "
                  f"{describe_bus(bus, args.interface, args.channel)}",
                  file=sys.stderr, flush=True)
            if not listen_only(bus):
                print(f"inpipe monitor: {args.interface or 'this interface'} has no listen-only "
                      "mode here; receiving only", file=sys.stderr)
            if args.lines:
                seen = monitor(bus, codec, sys.stdout, count=args.count,
                               duration_s=args.duration, log=log, keep=keep)
            else:
                from rich.console import Console

                seen = monitor_table(bus, codec, Console(), count=args.count,
                                     duration_s=args.duration, log=log, keep=keep).frames
        except KeyboardInterrupt:
            pass
        finally:
            bus.shutdown()
            if log is not None:
                log.stop()
    if seen >= 0:
        print(f"inpipe monitor: {seen} frame(s)", file=sys.stderr)
    return 0
