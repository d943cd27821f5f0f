"""What ``inpipe monitor`` shows: per message, the latest values, rate, age and errors.

:class:`MonitorTable` is fed every received frame (with the wall-clock time it arrived)
and keeps one row per message of the DBC (and per unknown frame ID): the latest decoded
values with their choice names and units, how many frames came, the rate over the last
:data:`RATE_WINDOW_S`, the time since the last one, and the end-to-end errors (bad CRC,
bad length, an alive counter that repeats with other data or jumps further than the time
since the last frame explains: dbc.counter's STALE; a frame after a pause, such as the
firmware's final BRAKE command when the lockstep SIM_Sync stops, is not an error). A
:class:`MessageFilter` keeps only the messages asked for by name or by sending node.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field

import can

from dbc import Codec
from dbc.codec import COUNTER_SIGNAL, CRC_SIGNAL
from dbc.counter import FreshnessCheck, Verdict
from inpipe.errors import ConfigError, FrameError

#: Window of the rate column [s].
RATE_WINDOW_S = 2.0


@dataclass(frozen=True)
class MessageFilter:
    """Messages to show: by name, by sending node, or (both empty) all of them."""

    names: frozenset[str] = frozenset()
    nodes: frozenset[str] = frozenset()

    @classmethod
    def from_options(cls, codec: Codec, names: Iterable[str],
                     nodes: Iterable[str]) -> MessageFilter:
        """Checked against the DBC: an unknown name is a one-line :class:`ConfigError`."""
        known = {info.name for info in codec.messages}
        senders = {s for info in codec.messages for s in info.senders}
        wanted = frozenset(names)
        bad = sorted(wanted - known)
        if bad:
            raise ConfigError(f"--message {bad[0]}: no such message in {codec.path.name} "
                              f"(messages: {', '.join(sorted(known))})")
        wanted_nodes = frozenset(nodes)
        bad = sorted(wanted_nodes - senders)
        if bad:
            raise ConfigError(f"--node {bad[0]}: no node sends in {codec.path.name} "
                              f"(nodes: {', '.join(sorted(senders))})")
        return cls(wanted, wanted_nodes)

    @property
    def everything(self) -> bool:
        return not self.names and not self.nodes

    def keeps(self, codec: Codec, frame_id: int) -> bool:
        """True for a frame ID the filter shows (unknown IDs only without a filter)."""
        if self.everything:
            return True
        name = codec.name_of(frame_id)
        if name is None:
            return False
        return name in self.names or bool(self.nodes & set(codec.info(name).senders))


#: The filter that keeps every frame.
EVERYTHING = MessageFilter()


@dataclass
class Row:
    """One message's line of the table."""

    name: str
    frame_id: int
    sender: str
    count: int = 0
    e2e_errors: int = 0
    last_error: str = ""
    last_seen_s: float | None = None
    values: str = ""
    arrivals: deque[float] = field(default_factory=deque)

    def rate_hz(self, now_s: float) -> float:
        """Frames per second over the last :data:`RATE_WINDOW_S` (0 once they stop)."""
        while self.arrivals and self.arrivals[0] < now_s - RATE_WINDOW_S:
            self.arrivals.popleft()
        if len(self.arrivals) < 2:
            return 0.0
        span = self.arrivals[-1] - self.arrivals[0]
        return (len(self.arrivals) - 1) / span if span > 0.0 else 0.0

    def age_s(self, now_s: float) -> float | None:
        return None if self.last_seen_s is None else now_s - self.last_seen_s


class MonitorTable:
    """The rows, updated frame by frame."""

    def __init__(self, codec: Codec, keep: MessageFilter = EVERYTHING) -> None:
        self.codec = codec
        self.filter = keep
        self.freshness = FreshnessCheck()
        self.rows: dict[int, Row] = {}
        for info in codec.messages:
            if keep.keeps(codec, info.frame_id):
                self.rows[info.frame_id] = Row(info.name, info.frame_id,
                                               ",".join(info.senders))
        self.frames = 0

    def update(self, msg: can.Message, now_s: float) -> bool:
        """Take one frame; False when the filter drops it."""
        ident = msg.arbitration_id
        if not self.filter.everything and (msg.is_extended_id
                                           or not self.filter.keeps(self.codec, ident)):
            return False
        self.frames += 1
        row = self.rows.get(ident) if not msg.is_extended_id else None
        if row is None:
            key = ident | (1 << 31) if msg.is_extended_id else ident
            row = self.rows.setdefault(key, Row(f"(unknown 0x{ident:X})", ident, "?"))
        row.count += 1
        row.last_seen_s = now_s
        row.arrivals.append(now_s)
        try:
            decoded = self.codec.decode(msg)
        except FrameError as err:
            row.e2e_errors += 1
            row.last_error = str(err).split(": ", 1)[-1]
            row.values = bytes(msg.data).hex(" ").upper()
            return True
        if decoded.counter is not None:
            cycle = self.codec.info(decoded.name).cycle_time_s or 0.02
            verdict = self.freshness.check(decoded.name, decoded.counter, bytes(msg.data),
                                           now_s, cycle)
            if verdict in (Verdict.FRESH, Verdict.RESYNC):  # RESYNC: after a long gap
                self.freshness.commit(decoded.name, decoded.counter, bytes(msg.data), now_s)
            if verdict.evidence:  # not loss, delay, reordering or a sender's pause
                row.e2e_errors += 1
                row.last_error = f"alive counter {decoded.counter} ({verdict.value})"
        row.values = ", ".join(self.codec.signal_text(decoded.name, sig, value)
                               for sig, value in decoded.signals.items()
                               if sig not in (CRC_SIGNAL, COUNTER_SIGNAL))
        return True

    def seen(self) -> list[Row]:
        """Rows in frame-ID order; messages not seen yet come last."""
        return sorted(self.rows.values(),
                      key=lambda r: (r.last_seen_s is None, r.frame_id))
