"""Load ``inpipe.dbc`` and encode/decode frames with cantools, adding AUTOSAR E2E P01."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import cast

import can
import cantools
import cantools.database
from e2e import p01

from inpipe.errors import ConfigError, FrameError

DBC_PATH = Path(__file__).with_name("inpipe.dbc")
CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "AliveCounter"
#: Profile 1 alive counter runs 0..14; 15 is invalid.
COUNTER_MODULO = 15
#: Bits of an 11-bit-ID classic frame that are subject to stuffing, without the data field.
_STUFFED_HEADER_BITS = 34
#: Bits not subject to stuffing: CRC delimiter, ACK slot+delimiter, EOF, intermission.
_UNSTUFFED_TRAILER_BITS = 13

Value = float | int


def frame_bits_worst_case(length: int) -> int:
    """Worst-case bits on the wire of a classic 11-bit frame with ``length`` data bytes.

    Stuffing can add one bit per four after the first (Davis et al., 2007):
    ``34 + 8n + 13 + floor((34 + 8n - 1) / 4)``, interframe space included.
    """
    stuffed = _STUFFED_HEADER_BITS + 8 * length
    return stuffed + _UNSTUFFED_TRAILER_BITS + (stuffed - 1) // 4


@dataclass(frozen=True)
class MessageInfo:
    """What the DBC says about one message, in plain Python types."""

    name: str
    frame_id: int
    length: int
    cycle_time_s: float | None
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    e2e_data_id: int | None
    sim_only: bool
    signals: tuple[str, ...]

    @property
    def protected(self) -> bool:
        return self.e2e_data_id is not None


@dataclass(frozen=True)
class Decoded:
    """A received frame in physical values; ``counter`` is None for unprotected frames."""

    name: str
    signals: Mapping[str, Value]
    counter: int | None


@dataclass
class E2EState:
    """Sender side of E2E Profile 1: the last alive counter sent, per message name."""

    counters: dict[str, int] = field(default_factory=dict)

    def next_counter(self, name: str) -> int:
        value = (self.counters.get(name, COUNTER_MODULO - 1) + 1) % COUNTER_MODULO
        self.counters[name] = value
        return value


def _attr(obj: object, name: str) -> object | None:
    attributes = getattr(getattr(obj, "dbc", None), "attributes", None) or {}
    attribute = attributes.get(name)
    return None if attribute is None else attribute.value


class Codec:
    """Encode and decode the project's frames; the only place that knows byte layouts."""

    def __init__(self, path: Path | str = DBC_PATH) -> None:
        path = Path(path)
        try:
            db = cantools.database.load_file(str(path), strict=True)
        except FileNotFoundError as err:
            raise ConfigError(f"{path}: DBC file not found") from err
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError(f"{path}: cannot read DBC file: {err}") from err
        except Exception as err:  # cantools raises its own parse errors of several kinds
            first_line = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise ConfigError(f"{path}: invalid DBC: {first_line}") from err
        if not isinstance(db, cantools.database.can.Database):
            raise ConfigError(f"{path}: not a CAN database")
        self.db: cantools.database.can.Database = db
        self.path = path
        baud = _attr(db, "Baudrate")
        #: The bus's bit rate [bit/s], the DBC's ``Baudrate`` attribute.
        if not isinstance(baud, int) or baud <= 0:
            raise ConfigError(f"{path}: no Baudrate attribute (the bus's bit rate)")
        self.bitrate = baud
        self._by_name = {m.name: m for m in self.db.messages}
        self._by_id = {m.frame_id: m for m in self.db.messages if not m.is_extended_frame}
        #: (frame ID, extended) -> message: what a received frame is looked up by
        self._by_key = {(m.frame_id, bool(m.is_extended_frame)): m for m in self.db.messages}
        self._info = {m.name: self._make_info(m) for m in self.db.messages}
        self._wrap = {
            m.name: {
                s.name: 1 << s.length for s in m.signals
                if _attr(s, "Wrapping") == 1 and s.scale == 1 and not s.is_signed
            }
            for m in self.db.messages
        }
        #: Wrapping signals with a scale (distances): (lowest value, span) in physical
        #: units; a value is reduced into [lowest, lowest + span).
        self._wrap_span = {
            m.name: {
                s.name: (float(s.minimum if s.minimum is not None else 0.0),
                         float((1 << s.length) * s.scale)) for s in m.signals
                if _attr(s, "Wrapping") == 1 and (s.scale != 1 or s.is_signed)
            }
            for m in self.db.messages
        }
        self._units = {m.name: {s.name: s.unit or "" for s in m.signals}
                       for m in self.db.messages}
        self._choice_names = {
            m.name: {s.name: {int(k): str(v) for k, v in s.choices.items()}
                     for s in m.signals if s.choices}
            for m in self.db.messages
        }
        self._limits = {
            m.name: {
                s.name: (s.minimum, s.maximum)
                for s in m.signals
                if s.minimum is not None and s.maximum is not None
            }
            for m in self.db.messages
        }

        #: The range and choice checks of each message's signals (out_of_range).
        self._checks = {
            m.name: tuple(
                (s.name, float(s.minimum), float(s.maximum), abs(float(s.scale)) / 2.0,
                 frozenset(int(k) for k in s.choices) if s.choices else None)
                for s in m.signals
                if s.minimum is not None and s.maximum is not None
                and s.name not in (CRC_SIGNAL, COUNTER_SIGNAL))
            for m in self.db.messages
        }

    @staticmethod
    def _make_info(message: cantools.database.Message) -> MessageInfo:
        cycle = message.cycle_time
        data_id = _attr(message, "E2E_DataID")
        names = tuple(s.name for s in message.signals)
        protected = isinstance(data_id, int) and data_id > 0
        if protected and (CRC_SIGNAL not in names or COUNTER_SIGNAL not in names):
            raise ConfigError(f"{message.name}: E2E_DataID set but no CRC/AliveCounter signals")
        return MessageInfo(
            name=message.name,
            frame_id=message.frame_id,
            length=message.length,
            cycle_time_s=None if not cycle else cycle / 1000.0,
            senders=tuple(message.senders),
            receivers=tuple(sorted({r for s in message.signals for r in s.receivers})),
            e2e_data_id=int(data_id) if protected and isinstance(data_id, int) else None,
            sim_only=_attr(message, "SimOnly") == 1,
            signals=names,
        )

    # -- what the DBC says -------------------------------------------------------------
    @property
    def messages(self) -> list[MessageInfo]:
        return list(self._info.values())

    def info(self, name: str) -> MessageInfo:
        try:
            return self._info[name]
        except KeyError:
            raise ValueError(f"no message {name!r} in {self.path.name}") from None

    def name_of(self, frame_id: int) -> str | None:
        message = self._by_id.get(frame_id)
        return None if message is None else str(message.name)

    def knows(self, msg: can.Message) -> bool:
        """Whether the DBC has a message of this frame's ID (and ID type): a data frame
        that does not decode is then a frame of ours that is not intact; any other is
        another node's (error frames have no ID: False)."""
        return not msg.is_error_frame and \
            (msg.arbitration_id, bool(msg.is_extended_id)) in self._by_key

    def wrap_modulus(self, name: str, signal: str) -> int:
        """Modulus of a wrapping counter signal (attribute ``Wrapping``)."""
        try:
            return self._wrap[name][signal]
        except KeyError:
            raise ValueError(f"{name}.{signal} is not a wrapping signal") from None

    def wrap_span(self, name: str, signal: str) -> float:
        """Span of a wrapping scaled signal (a distance) in its physical unit: its values
        repeat after this much (attribute ``Wrapping``; receivers unwrap, see
        :class:`Unwrap`)."""
        try:
            return self._wrap_span[name][signal][1]
        except KeyError:
            raise ValueError(f"{name}.{signal} is not a wrapping scaled signal") from None

    def choices(self, name: str, signal: str) -> dict[int, str]:
        return dict(self._choice_names[name].get(signal, {}))

    def unit(self, name: str, signal: str) -> str:
        """The signal's unit as the DBC writes it ("" for none)."""
        return self._units[name][signal]

    def value_text(self, name: str, signal: str, value: Value) -> str:
        """A decoded value as a person reads it: the choice name where the DBC names the
        value (``RUNNING``), else the number (10 significant digits)."""
        named = self._choice_names[name].get(signal)
        if named is not None and float(value).is_integer() and int(value) in named:
            return named[int(value)]
        return f"{value:.10g}" if isinstance(value, float) else str(value)

    def signal_text(self, name: str, signal: str, value: Value) -> str:
        """``Signal=value unit`` (no unit where the DBC has none or "1")."""
        unit = self._units[name][signal]
        text = self.value_text(name, signal, value)
        return f"{signal}={text}" if unit in ("", "1") else f"{signal}={text} {unit}"

    # -- encoding ----------------------------------------------------------------------
    def encode(self, name: str, signals: Mapping[str, Value], counter: int | None = None) -> bytes:
        """Pure builder: physical values to payload bytes, with E2E protection if the DBC
        asks for it. Values beyond a signal's physical range saturate at the range (a real
        sensor or driver saturates too); wrapping counters are reduced modulo their width.
        """
        message = self._by_name.get(name)
        if message is None:
            raise ValueError(f"no message {name!r} in {self.path.name}")
        info = self._info[name]
        values: dict[str, Value] = {}
        limits = self._limits[name]
        wrap, spans = self._wrap[name], self._wrap_span[name]
        for key, value in signals.items():
            if key in wrap:
                values[key] = int(value) % wrap[key]
            elif key in spans and math.isfinite(value) and \
                    not limits[key][0] <= value <= limits[key][1]:
                values[key] = _wrapped(value, *spans[key], limits[key][1])
            elif key in limits:
                lo, hi = limits[key]
                values[key] = min(max(value, lo), hi)
            else:
                values[key] = value
        if info.e2e_data_id is not None:
            if counter is None:
                raise ValueError(f"{name} is E2E protected: a counter is required")
            values[CRC_SIGNAL] = 0
            values[COUNTER_SIGNAL] = counter
        try:
            data = bytearray(message.encode(values, scaling=True, strict=False))
        except (KeyError, ValueError, cantools.database.EncodeError) as err:
            raise ValueError(f"cannot encode {name}: {err}") from err
        if info.e2e_data_id is not None:
            p01.e2e_p01_protect(data, info.e2e_data_id, increment_counter=False)
        return bytes(data)

    def message(
        self,
        name: str,
        signals: Mapping[str, Value],
        e2e: E2EState | None = None,
        timestamp: float = 0.0,
    ) -> can.Message:
        """Build a ``can.Message`` (protected messages take their counter from ``e2e``)."""
        info = self._info[name]
        counter = None
        if info.e2e_data_id is not None:
            if e2e is None:
                raise ValueError(f"{name} is E2E protected: an E2EState is required")
            counter = e2e.next_counter(name)
        return can.Message(
            timestamp=timestamp,
            arbitration_id=info.frame_id,
            is_extended_id=False,
            data=self.encode(name, signals, counter),
        )

    # -- decoding ----------------------------------------------------------------------
    def out_of_range(self, decoded: Decoded) -> str | None:
        """Why a decoded frame carries a value its DBC does not allow (None: it does
        not): a signal beyond its physical range (by more than half its resolution) or a
        value missing from its choice table. E2E checks the bytes, not their meaning."""
        for signal, lo, hi, slack, names in self._checks[decoded.name]:
            value = decoded.signals[signal]
            if not lo - slack <= value <= hi + slack:
                return f"{decoded.name}.{signal} = {value:g} outside [{lo:g}, {hi:g}]"
            if names is not None and value not in names:
                return f"{decoded.name}.{signal} = {value:g} not in its value table"
        return None

    def decode(self, msg: can.Message) -> Decoded:
        """Decode a received frame; raises :class:`FrameError` for anything not ours or
        not intact (an ID, or ID type, the DBC does not have; a remote or error frame; a
        CAN FD frame of a message the DBC defines as classic; wrong length, bad CRC)."""
        _check_data_frame(msg)
        message = self._by_key.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if message is None:
            kind = "extended " if msg.is_extended_id else ""
            raise FrameError(f"unknown {kind}frame ID 0x{msg.arbitration_id:X}")
        fd = msg.is_fd or msg.bitrate_switch or msg.error_state_indicator
        if fd and not message.is_fd:
            raise FrameError(f"CAN FD frame 0x{msg.arbitration_id:X} of {message.name}, a "
                             "classic CAN message")
        info = self._info[message.name]
        data = bytes(msg.data)
        if len(data) != info.length:
            raise FrameError(f"{info.name}: length {len(data)}, expected {info.length}")
        counter = None
        if info.e2e_data_id is not None:
            if not p01.e2e_p01_check(bytearray(data), info.e2e_data_id):
                raise FrameError(f"{info.name}: E2E CRC mismatch")
            counter = data[1] & 0x0F
            if counter >= COUNTER_MODULO:
                raise FrameError(f"{info.name}: invalid alive counter {counter}")
        try:
            signals = message.decode(data, decode_choices=False, scaling=True)
        except Exception as err:  # cantools DecodeError and struct errors
            raise FrameError(f"{info.name}: {err}") from err
        if not isinstance(signals, dict):
            raise FrameError(f"{info.name}: multiplexed frames are not supported")
        return Decoded(info.name, cast(dict[str, Value], signals), counter)

    def with_counter(self, msg: can.Message, counter: int) -> bytes:
        """The payload of protected ``msg`` with its alive counter set to ``counter`` and
        the CRC recomputed (fault injection: a sender whose counter freezes)."""
        info = self._info.get(self.name_of(msg.arbitration_id) or "")
        if info is None or info.e2e_data_id is None or len(msg.data) != info.length:
            raise ValueError(f"0x{msg.arbitration_id:X}: not a protected frame of ours")
        data = bytearray(msg.data)
        data[1] = (data[1] & 0xF0) | (counter % COUNTER_MODULO)
        p01.e2e_p01_protect(data, info.e2e_data_id, increment_counter=False)
        return bytes(data)


def _check_data_frame(msg: can.Message) -> None:
    """Refuse what is not a data frame (error and remote frames)."""
    if msg.is_error_frame:
        raise FrameError("error frame")
    if msg.is_remote_frame:
        raise FrameError(f"remote frame 0x{msg.arbitration_id:X}")


@cache
def load_codec(path: str = str(DBC_PATH)) -> Codec:
    """The codec for ``path`` (cached: the DBC is parsed once per process)."""
    return Codec(path)


def _wrapped(value: float, lowest: float, span: float, highest: float) -> float:
    """``value`` reduced into ``[lowest, lowest + span)``, within ``highest`` (a value a
    rounding puts on ``lowest + span`` is ``lowest``)."""
    wrapped = value - span * math.floor((value - lowest) / span)
    return lowest if wrapped > highest else max(wrapped, lowest)


class Unwrap:
    """A wrapping scaled signal (a distance) back to a running value: a step of more
    than half the ``span`` (:meth:`Codec.wrap_span`) between two values is a wrap, and
    the value is the signal plus the whole spans wrapped (so, before the first wrap,
    the signal itself, to the bit)."""

    def __init__(self, span: float) -> None:
        self.span = span
        self.laps = 0
        self._last: float | None = None

    def __call__(self, raw: float) -> float:
        last = self._last
        if last is not None and math.isfinite(raw):
            step = raw - last
            if step < -self.span / 2.0:
                self.laps += 1
            elif step > self.span / 2.0:
                self.laps -= 1
        if math.isfinite(raw):
            self._last = raw
        return raw + self.laps * self.span if self.laps else raw
