"""Fault injection: a python-can bus wrapper driven by a seeded RNG and a fault plan.

A :class:`FaultPlan` is a list of :class:`FaultSpec` (from TOML or built in by name);
:class:`FaultInjector` holds the RNG, the plan's clock and the statistics, and can be
shared by several :class:`FaultyBus` wrappers (one per node) so that "5 % of all frames"
means all frames on the bus. Faults act on the frames a wrapped bus *sends* (a faulty
transmitter or wire), or on those it receives with ``side="rx"``.

Time for the plan is never wall time: it is the ``clock`` callable when given (in
lockstep: the simulated time), otherwise the largest frame timestamp seen (the plant
stamps its frames with simulated time). Same seed, same plan: same faults.
"""


from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from dbc import Codec
from hil.faults.plan import NON_FRAME_KINDS, FaultPlan, FaultSpec
from inpipe.errors import FrameError


# -- the injector ------------------------------------------------------------------------
def _copy(msg: can.Message, data: bytes | None = None, fd: bool | None = None) -> can.Message:
    return can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                       is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                       is_error_frame=msg.is_error_frame, channel=msg.channel,
                       dlc=msg.dlc, data=bytes(msg.data) if data is None else data,
                       is_fd=msg.is_fd if fd is None else fd)


@dataclass
class FaultStats:
    injected: dict[str, int] = field(default_factory=dict)
    corrupted: set[tuple[int, bytes]] = field(default_factory=set)
    corrupted_accepted: int = 0
    #: Frames the injector put on the bus (copies, altered frames, floods) ...
    injected_frames: int = 0
    #: ... and what the receivers' checks did with them and with the genuine frames
    #: (counted only where every node's bus is wrapped on one in-process virtual bus).
    injected_accepted: int = 0
    #: ... of which while the motor was driven (what a stale frame could steer)
    injected_accepted_driving: int = 0
    injected_rejected: int = 0
    collateral_rejected: int = 0

    def count(self, kind: str, n: int = 1) -> None:
        self.injected[kind] = self.injected.get(kind, 0) + n

    @property
    def total(self) -> int:
        return sum(self.injected.values())


@dataclass
class _Channel:
    """Per-wrapper state: held (delayed or reordered) frames and the replay history."""

    held: list[tuple[float, int, can.Message]] = field(default_factory=list)
    reorder: can.Message | None = None
    #: Per frame ID, the frames sent (as long as the plan's oldest replay needs).
    history: dict[int, deque[can.Message]] = field(default_factory=dict)
    #: Per (fault index, frame ID), the stored frame of a ``store_match`` replay.
    stored: dict[tuple[int, int], can.Message] = field(default_factory=dict)


class FaultInjector:
    """Applies a plan to frames. Shared by the wrappers of one run."""

    def __init__(self, plan: FaultPlan, rng: np.random.Generator, codec: Codec,
                 clock: Callable[[], float] | None = None) -> None:
        self.plan = plan
        self.rng = rng
        self.codec = codec
        self.clock = clock
        self.stats = FaultStats()
        self._now = 0.0
        self._seq = 0
        self._frozen: dict[tuple[int, int], int] = {}  # (fault index, ID) -> counter
        self._frozen_values: dict[tuple[int, int], dict[str, float | int]] = {}
        self._babble_sent: dict[int, int] = {}
        self._sim_ids = frozenset(m.frame_id for m in codec.messages if m.sim_only)
        self._depth = max((f.replay_age for f in plan.faults if f.kind == "replay"),
                          default=1) + 1
        #: Frames made by the injector, by object id, until they are sent; each is held so
        #: that its id cannot pass to a genuine frame (CPython reuses a collected object's).
        self._made: dict[int, can.Message] = {}
        #: Wrappers told which received frame was injected (see ``track_receivers``).
        self._receivers: list[FaultyBus] = []
        #: Set by a runner whose every node is wrapped on one in-process virtual bus.
        self.track_receivers = False
        #: Whether the motor is being driven (set by the runner each cycle).
        self.driving = False
        #: Plan time of the first fault actually injected (None: none yet).
        self.first_injection_s: float | None = None

    def now(self, msg: can.Message | None = None) -> float:
        if self.clock is not None:
            return self.clock()
        if msg is not None and math.isfinite(msg.timestamp):
            self._now = max(self._now, msg.timestamp)
        return self._now

    def stalled(self, now: float) -> bool:
        """Whether the firmware's control task is stalled at plan time ``now`` (a
        ``stall`` fault active); each stalled step is counted as injected."""
        if not any(f.kind == "stall" and f.active(now) for f in self.plan.faults):
            return False
        self.stats.count("stall")
        if self.first_injection_s is None:
            self.first_injection_s = now
        return True

    def is_corrupted(self, msg: can.Message) -> bool:
        return (msg.arbitration_id, bytes(msg.data)) in self.stats.corrupted

    def accept_hook(self, msg: can.Message) -> None:
        """For ``Firmware.on_accept`` / ``PlantNode.on_accept``: counts corrupted frames
        that got through every check (the campaign wants zero)."""
        if self.is_corrupted(msg):
            self.stats.corrupted_accepted += 1

    def _babble(self, now: float) -> list[can.Message]:
        """The flood owed up to ``now``: rate x (time since the fault began), in total."""
        out: list[can.Message] = []
        for k, f in enumerate(self.plan.faults):
            if f.kind != "babble" or now < f.start_s:
                continue
            owed = int(_on_time(f, min(now, f.end_s)) * f.rate_hz + 1e-6)
            n = owed - self._babble_sent.get(k, 0)
            if n <= 0:
                continue
            self._babble_sent[k] = owed
            payloads = self.rng.integers(0, 256, size=(n, 8), dtype=np.uint8)
            out.extend(self._made_frame(can.Message(
                timestamp=now, arbitration_id=f.babble_id, is_extended_id=False,
                data=bytes(p))) for p in payloads)
            self.stats.count("babble", n)
        return out

    def _made_frame(self, msg: can.Message) -> can.Message:
        self._made[id(msg)] = msg
        return msg

    def was_made(self, msg: can.Message) -> bool:
        """Whether ``msg`` (about to be sent) was made by the injector; forgets it."""
        if self._made.get(id(msg)) is msg:
            del self._made[id(msg)]
            self.stats.injected_frames += 1
            return True
        return False

    def register(self, bus: FaultyBus) -> None:
        self._receivers.append(bus)

    def sent(self, sender: FaultyBus, injected: bool) -> None:
        """A frame went out through ``sender``: every other wrapper will receive it."""
        if self.track_receivers:
            for bus in self._receivers:
                if bus is not sender:
                    bus.pending.append(injected)

    def _rewrite(self, k: int, f: FaultSpec, msg: can.Message) -> can.Message | None:
        """``msg`` with signals of ``f`` changed (live counter, CRC recomputed): frozen at
        their first value (freeze_value), set to ``f.values`` (set_value) or shifted by
        them (offset_value; a wrapping counter wraps); None when the frame is not a
        protected frame of ours."""
        try:
            d = self.codec.decode(msg)
        except FrameError:
            return None
        if d.counter is None:
            return None
        values = {n: v for n, v in d.signals.items() if n not in ("CRC", "AliveCounter")}
        if f.kind == "freeze_value":
            values.update(self._frozen_values.setdefault(
                (k, msg.arbitration_id),
                {n: d.signals[n] for n in f.signals if n in d.signals}))
        else:
            for name, amount in f.values:
                if name in values:
                    values[name] = amount if f.kind == "set_value" else values[name] + (
                        round(amount) if isinstance(values[name], int) else amount)
        return _copy(msg, self.codec.encode(d.name, values, d.counter))

    def _matches_store(self, f: FaultSpec, msg: can.Message) -> bool:
        name, _, value = f.store_match.partition("=")
        try:
            d = self.codec.decode(msg)
        except FrameError:
            return False
        if name not in d.signals:
            return False
        choices = self.codec.choices(d.name, name)
        return choices.get(int(d.signals[name])) == value or str(d.signals[name]) == value

    def _hit(self, f: FaultSpec) -> bool:
        return f.probability >= 1.0 or bool(self.rng.random() < f.probability)

    def process(self, msg: can.Message, chan: _Channel) -> list[can.Message]:
        """The frames that go out (or in) instead of ``msg``, in order."""
        before = self.stats.total
        out = self._process(msg, chan)
        if self.first_injection_s is None and self.stats.total > before:
            self.first_injection_s = self._now
        return out

    def _process(self, msg: can.Message, chan: _Channel) -> list[can.Message]:
        now = self._now = self.now(msg)
        out = self._babble(now)
        due = sorted(h for h in chan.held if h[0] <= now)
        chan.held = [h for h in chan.held if h[0] > now]
        out.extend(m for _, _, m in due)
        step = _Step(msg, chan, now, [msg])
        for k, f in enumerate(self.plan.faults):
            if f.store_match and f.matches(msg.arbitration_id, self._sim_ids) and \
                    self._matches_store(f, msg):
                chan.stored[(k, msg.arbitration_id)] = _copy(msg)
            if f.kind in NON_FRAME_KINDS or not f.active(now) or \
                    not f.matches(msg.arbitration_id, self._sim_ids):
                continue
            always = _ALWAYS.get(f.kind)
            if always is not None:
                if always(self, k, f, step):
                    break
                continue
            # the RNG is drawn for every active, matching random fault, in plan order
            if self._hit(f) and _RANDOM[f.kind](self, k, f, step):
                break
        chan.history.setdefault(msg.arbitration_id, deque(maxlen=self._depth)).append(_copy(msg))
        out.extend(step.frames)
        if step.frames and chan.reorder is not None:
            out.append(chan.reorder)
            chan.reorder = None
        out.extend(step.replays)
        return out

    # -- one method per kind: each changes ``step`` and says whether the frame is gone --
    def _silence(self, k: int, f: FaultSpec, step: _Step) -> bool:
        self.stats.count("silence")
        step.frames = []
        return True

    def _freeze_counter(self, k: int, f: FaultSpec, step: _Step) -> bool:
        msg, key = step.msg, (k, step.msg.arbitration_id)
        try:
            if key not in self._frozen:
                self._frozen[key] = int(msg.data[1]) & 0x0F
            else:
                step.frames = [self._made_frame(
                    _copy(msg, self.codec.with_counter(msg, self._frozen[key])))]
                self.stats.count("freeze_counter")
        except (ValueError, IndexError):
            pass
        return False

    def _rewrite_kind(self, k: int, f: FaultSpec, step: _Step) -> bool:
        changed = self._rewrite(k, f, step.frames[0]) if step.frames else None
        if changed is not None and changed.data != step.frames[0].data:
            step.frames = [self._made_frame(changed)]
            self.stats.count(f.kind)
        return False

    def _fd(self, k: int, f: FaultSpec, step: _Step) -> bool:
        if step.frames:
            step.frames = [self._made_frame(_copy(step.frames[0], fd=True))]
            self.stats.count("fd")
        return False

    def _drop(self, k: int, f: FaultSpec, step: _Step) -> bool:
        self.stats.count("drop")
        step.frames = []
        return True

    def _bitflip(self, k: int, f: FaultSpec, step: _Step) -> bool:
        msg = step.msg
        if len(msg.data) > 0:
            data = bytearray(step.frames[0].data)
            bit = int(self.rng.integers(0, 8 * len(data)))
            data[bit // 8] ^= 1 << (bit % 8)
            step.frames = [self._made_frame(_copy(msg, bytes(data)))]
            self.stats.corrupted.add((msg.arbitration_id, bytes(data)))
            self.stats.count("bitflip")
        return False

    def _duplicate(self, k: int, f: FaultSpec, step: _Step) -> bool:
        step.frames = [*step.frames, self._made_frame(_copy(step.frames[0]))]
        self.stats.count("duplicate")
        return False

    def _delay(self, k: int, f: FaultSpec, step: _Step) -> bool:
        self._seq += 1
        step.chan.held.append((step.now + f.delay_s, self._seq, step.frames[0]))
        self.stats.count("delay")
        step.frames = []
        return True

    def _reorder(self, k: int, f: FaultSpec, step: _Step) -> bool:
        if step.chan.reorder is not None:
            return False
        step.chan.reorder = step.frames[0]
        self.stats.count("reorder")
        step.frames = []
        return True

    def _replay(self, k: int, f: FaultSpec, step: _Step) -> bool:
        chan, frame_id = step.chan, step.msg.arbitration_id
        if f.store_match:
            stored = chan.stored.get((k, frame_id))
        else:
            old = chan.history.get(frame_id, ())
            stored = old[-f.replay_age] if len(old) >= f.replay_age else None
        if stored is not None:
            step.replays.append(self._made_frame(_copy(stored)))
            self.stats.count("replay")
        return False


@dataclass
class _Step:
    """One frame going through the plan: what goes out instead of it, and the replays."""

    msg: can.Message
    chan: _Channel
    now: float
    frames: list[can.Message]
    replays: list[can.Message] = field(default_factory=list)


_Kind = Callable[[FaultInjector, int, FaultSpec, _Step], bool]
#: Kinds that act whenever they are active on the frame.
_ALWAYS: dict[str, _Kind] = {
    "silence": FaultInjector._silence, "freeze_counter": FaultInjector._freeze_counter,
    "freeze_value": FaultInjector._rewrite_kind, "set_value": FaultInjector._rewrite_kind,
    "offset_value": FaultInjector._rewrite_kind, "fd": FaultInjector._fd}
#: Kinds that act with their probability.
_RANDOM: dict[str, _Kind] = {
    "drop": FaultInjector._drop, "bitflip": FaultInjector._bitflip,
    "duplicate": FaultInjector._duplicate, "delay": FaultInjector._delay,
    "reorder": FaultInjector._reorder, "replay": FaultInjector._replay}


class FaultyBus(can.BusABC):
    """A ``can.BusABC`` around any other bus that injects the faults of ``injector``
    into what it sends (``side="tx"``, the default) or receives (``side="rx"``)."""

    def __init__(self, inner: can.BusABC, injector: FaultInjector, side: str = "tx",
                 **kwargs: Any) -> None:
        if side not in ("tx", "rx"):
            raise ValueError("side must be 'tx' or 'rx'")
        self.inner = inner
        self.injector = injector
        self.side = side
        self._chan = _Channel()
        self._rx: deque[can.Message] = deque()
        #: Whether each frame this bus will receive was injected (``track_receivers``).
        self.pending: deque[bool] = deque()
        #: Whether the frame last received was injected (None: not known).
        self.last_injected: bool | None = None
        injector.register(self)
        self.channel_info = f"faulty({getattr(inner, 'channel_info', '?')})"
        super().__init__(channel=str(getattr(inner, "channel", None) or "faulty"), **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.side == "rx":
            self.inner.send(msg, timeout)
            return
        for out in self.injector.process(msg, self._chan):
            injected = self.injector.was_made(out)
            self.inner.send(out, timeout)
            self.injector.sent(self, injected)

    def accepted(self, msg: can.Message) -> None:
        """For a node's ``on_accept``: the frame last received passed every check."""
        self.injector.accept_hook(msg)
        if self.last_injected:
            self.injector.stats.injected_accepted += 1
            if self.injector.driving:
                self.injector.stats.injected_accepted_driving += 1

    def rejected(self, msg: can.Message) -> None:
        """For a node's ``on_reject``: the frame last received was refused."""
        stats = self.injector.stats
        if self.last_injected:
            stats.injected_rejected += 1
        elif self.last_injected is not None:
            stats.collateral_rejected += 1

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.side == "tx":
            msg = self.inner.recv(timeout)
            if msg is not None:
                self.last_injected = self.pending.popleft() if self.pending else None
            return msg, False
        while not self._rx:
            msg = self.inner.recv(timeout)
            if msg is None:
                return None, False
            self._rx.extend(self.injector.process(msg, self._chan))
        return self._rx.popleft(), False

    @property
    def state(self) -> can.BusState:
        return self.inner.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.inner.state = new_state

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def _on_time(f: FaultSpec, until: float) -> float:
    """Time a babble fault has been flooding from its start to ``until``."""
    span = max(0.0, until - f.start_s)
    if f.on_s <= 0.0:
        return span
    cycle = f.on_s + f.off_s
    return (span // cycle) * f.on_s + min(span % cycle, f.on_s)

