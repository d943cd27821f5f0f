"""Opening python-can buses for the nodes of a run."""

from __future__ import annotations

import inspect
import itertools
import queue
import time
from collections import deque
from typing import Any

import can
from can.interfaces import virtual
from can.interfaces.virtual import VirtualBus

from dbc import Codec
from inpipe.errors import ConfigError

DEFAULT_INTERFACE = "virtual"
_run_ids = itertools.count(1)


def fresh_virtual_channel() -> str:
    """A virtual channel name no other run in this process uses."""
    return f"inpipe-{next(_run_ids)}"


class SharedVirtualBus(VirtualBus):
    """python-can's virtual bus, handing each receiver a plain copy of the frame (its
    fields and a copy of its data) where python-can deep-copies it: the same frames,
    without ``copy.deepcopy`` on the hot path; an unbounded receive queue is a
    ``queue.SimpleQueue`` (no condition variables)."""

    def __init__(self, channel: Any = None, receive_own_messages: bool = False,
                 rx_queue_size: int = 0, **kwargs: Any) -> None:
        super().__init__(channel=channel, receive_own_messages=receive_own_messages,
                         rx_queue_size=rx_queue_size, **kwargs)
        if rx_queue_size == 0:
            with virtual.channels_lock:
                simple: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
                self.channel[self.channel.index(self.queue)] = simple  # type: ignore[call-overload]
                self.queue = simple  # type: ignore[assignment]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        full = False
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            out = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                              is_extended_id=msg.is_extended_id,
                              is_remote_frame=msg.is_remote_frame,
                              is_error_frame=msg.is_error_frame, channel=self.channel_id,
                              dlc=msg.dlc, data=bytes(msg.data), is_fd=msg.is_fd,
                              is_rx=bus_queue is not self.queue,
                              bitrate_switch=msg.bitrate_switch,
                              error_state_indicator=msg.error_state_indicator,
                              check=False)
            try:
                bus_queue.put(out, block=True, timeout=timeout)
            except queue.Full:
                full = True
        if full:
            raise can.CanOperationError("Could not send message to one or more recipients")


def open_bus(interface: str | None, channel: str | None, bitrate: int | None = None,
             **kwargs: Any) -> can.BusABC:
    """``can.Bus`` with a one-line :class:`ConfigError` instead of a traceback.

    ``interface`` or ``channel`` None fall back on python-can's own configuration
    (``~/.canrc``, ``CAN_INTERFACE``, ``CAN_CHANNEL``...).
    """
    config: dict[str, Any] = dict(kwargs)
    if interface is not None:
        config["interface"] = interface
    if channel is not None:
        config["channel"] = channel
    if bitrate is not None and interface not in ("virtual", "socketcan"):
        config["bitrate"] = bitrate
    if interface == "virtual":
        config.setdefault("preserve_timestamps", True)
    try:
        if interface == "virtual":
            config.pop("interface")
            return SharedVirtualBus(**config)
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as err:
        where = f"{interface or '(python-can config)'} {channel or ''}".strip()
        raise ConfigError(f"cannot open CAN bus {where}: {err}") from None


def describe_bus(bus: can.BusABC, interface: str | None, channel: str | None) -> str:
    """What a node says it listens on: python-can's ``channel_info`` where the interface
    sets one (most leave python-can's "unknown"), else interface and channel."""
    info = str(getattr(bus, "channel_info", "") or "")
    if info and info != "unknown":
        return info
    name = interface or type(bus).__name__
    where = channel if channel is not None else getattr(bus, "channel", None)
    return f"{name} channel {where}" if where not in (None, "") else f"{name} (default channel)"

def channel_name(bus: can.BusABC, channel: str | None) -> str:
    """The channel a bus is on, as one word for a log's channel column: the one asked
    for, else the bus's own ``channel`` or ``channel_id`` (socketcan's can0, virtual),
    else its interface's default channel (python-can's udp_multicast: its IPv6 group),
    else the interface's class."""
    for name in (channel, getattr(bus, "channel", None), getattr(bus, "channel_id", None)):
        if isinstance(name, str | int) and not isinstance(name, bool) and str(name).strip():
            return str(name).strip()
    param = inspect.signature(type(bus).__init__).parameters.get("channel")
    if param is not None and isinstance(param.default, str | int) and str(param.default):
        return str(param.default)
    return type(bus).__name__


class OwnFrameFilter(can.BusABC):
    """A ``can.BusABC`` around a node's bus that drops the node's own frames looped back
    by the interface: udp_multicast delivers every frame to its own sender too, whatever
    ``receive_own_messages`` says. A received frame with an ID the node sends (the DBC's
    senders) is an echo only when it carries the bytes of a frame this node sent within
    ``ECHO_S`` (each sent frame matches one echo); any other is another sender's, and is
    passed on (``foreign`` counts them): a second host on the bus is seen, not hidden."""

    #: A sent frame's echo is expected within this many seconds (on loopback it comes
    #: within a millisecond; this is longer than any stall of the node a run survives,
    #: so a node that wakes from one still knows its own echoes in the backlog).
    ECHO_S = 30.0

    def __init__(self, inner: can.BusABC, own_ids: frozenset[int], **kwargs: Any) -> None:
        self.inner = inner
        self.own_ids = own_ids
        #: Frames dropped as the node's own.
        self.dropped = 0
        #: Frames with one of the node's IDs that it did not send.
        self.foreign = 0
        #: The send times of the frames whose echo has not come yet, by ID and bytes.
        self._pending: dict[tuple[int, bytes], deque[float]] = {}
        super().__init__(channel=str(getattr(inner, "channel", None) or "own-filter"),
                         **kwargs)
        self.channel_info = getattr(inner, "channel_info", "?")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)
        if msg.arbitration_id in self.own_ids and not msg.is_extended_id:
            now = time.monotonic()
            self._pending.setdefault((msg.arbitration_id, bytes(msg.data)),
                                     deque()).append(now)
            if len(self._pending) > self.MAX_PENDING:
                self._expire(now)

    #: Distinct frames awaiting their echo beyond which the stale ones are forgotten.
    MAX_PENDING = 1024

    def _expire(self, now: float) -> None:
        """Forget sent frames whose echo has not come within ``ECHO_S`` (an interface
        that does not loop frames back)."""
        for key in list(self._pending):
            times = self._pending[key]
            while times and now - times[0] > self.ECHO_S:
                times.popleft()
            if not times:
                del self._pending[key]

    def _is_echo(self, msg: can.Message) -> bool:
        """Whether ``msg`` is the echo of a frame this node sent (each send matches one
        echo, the oldest first, within ``ECHO_S``)."""
        key = (msg.arbitration_id, bytes(msg.data))
        times = self._pending.get(key)
        if times is None:
            return False
        now = time.monotonic()
        while times and now - times[0] > self.ECHO_S:
            times.popleft()
        echo = bool(times)
        if echo:
            times.popleft()
        if not times:
            del self._pending[key]
        return echo

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            msg = self.inner.recv(left)
            if msg is None or msg.is_error_frame or msg.is_extended_id or \
                    msg.arbitration_id not in self.own_ids:
                return msg, False
            if not self._is_echo(msg):
                self.foreign += 1
                return msg, False
            self.dropped += 1

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def own_ids(codec: Codec, node: str) -> frozenset[int]:
    """The frame IDs ``node`` ("PLANT", "FW", "HOST") sends, from the DBC."""
    return frozenset(m.frame_id for m in codec.messages if node in m.senders)


def open_node_bus(node: str, codec: Codec, interface: str | None, channel: str | None,
                  bitrate: int | None = None, **kwargs: Any) -> can.BusABC:
    """:func:`open_bus` for ``node``, its own frames filtered out of what it receives
    (python-can's virtual bus without ``receive_own_messages`` never loops them back: it
    needs no filter)."""
    bus = open_bus(interface, channel, bitrate, **kwargs)
    if isinstance(bus, SharedVirtualBus) and not bus.receive_own_messages:
        return bus
    return OwnFrameFilter(bus, own_ids(codec, node))
