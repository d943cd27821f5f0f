"""Shared hypothesis strategies for the fuzz tests (tests/test_fuzz_*.py)."""

from __future__ import annotations

import math
from typing import NamedTuple

import can
from hypothesis import strategies as st

from dbc import load_codec
from dbc.codec import COUNTER_MODULO, COUNTER_SIGNAL, CRC_SIGNAL

_codec = load_codec()
KNOWN_IDS = sorted(m.frame_id for m in _codec.messages)
PROTECTED = [m for m in _codec.messages if m.protected]

ids = st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x7FF))


@st.composite
def raw_frames(draw: st.DrawFn) -> can.Message:
    """Any classic frame: any ID, DLC, payload, flags."""
    extended = draw(st.booleans())
    frame_id = draw(st.integers(0, 0x1FFFFFFF)) if extended else draw(ids)
    kind = draw(st.sampled_from(["data", "data", "data", "remote", "error", "fd"]))
    data = draw(st.binary(max_size=8)) if kind != "remote" else b""
    return can.Message(arbitration_id=frame_id, is_extended_id=extended, data=data,
                       is_remote_frame=kind == "remote", is_error_frame=kind == "error",
                       is_fd=kind == "fd", dlc=draw(st.integers(0, 8)) if kind == "remote"
                       else None)


@st.composite
def protected_frames(draw: st.DrawFn) -> can.Message:
    """A well-formed frame of ours (valid CRC) with arbitrary signal values and counter,
    then maybe one corrupted byte: reaches the handlers past the E2E check."""
    info = draw(st.sampled_from(_codec.messages))
    values = {name: draw(st.floats(-1e6, 1e6, allow_nan=False)) for name in info.signals
              if name not in (CRC_SIGNAL, COUNTER_SIGNAL)}
    counter = draw(st.integers(0, COUNTER_MODULO - 1)) if info.protected else None
    try:
        data = bytearray(_codec.encode(info.name, values, counter))
    except ValueError:
        data = bytearray(info.length)
    if data and draw(st.integers(0, 3)) == 0:
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return can.Message(arbitration_id=info.frame_id, is_extended_id=False, data=bytes(data))


frames = st.one_of(raw_frames(), protected_frames())
frame_lists = st.lists(frames, max_size=40)


class Sent(NamedTuple):
    """A frame of ours and what it was built from."""

    name: str
    values: dict[str, float]
    counter: int | None
    msg: can.Message


def _raw_range(minimum: float, maximum: float, scale: float, offset: float) -> tuple[int, int]:
    low = math.ceil((minimum - offset) / scale - 1e-9)
    high = math.floor((maximum - offset) / scale + 1e-9)
    return low, high


@st.composite
def sent_frames(draw: st.DrawFn, protected_only: bool = False) -> Sent:
    """A frame of any message of the DBC (or of a protected one) with every signal at a
    value the DBC can carry exactly (a whole number of its resolution, within its
    range), and its alive counter."""
    info = draw(st.sampled_from(PROTECTED if protected_only else _codec.messages))
    message = _codec.db.get_message_by_name(info.name)
    values: dict[str, float] = {}
    for sig in message.signals:
        if sig.name in (CRC_SIGNAL, COUNTER_SIGNAL):
            continue
        assert sig.minimum is not None and sig.maximum is not None
        low, high = _raw_range(sig.minimum, sig.maximum, sig.scale, sig.offset)
        values[sig.name] = draw(st.integers(low, high)) * sig.scale + sig.offset
    counter = draw(st.integers(0, COUNTER_MODULO - 1)) if info.protected else None
    msg = can.Message(arbitration_id=info.frame_id, is_extended_id=False,
                      data=_codec.encode(info.name, values, counter))
    return Sent(info.name, values, counter, msg)


@st.composite
def corrupted_frames(draw: st.DrawFn) -> can.Message:
    """A protected frame of ours with one byte changed (to any other value)."""
    sent = draw(sent_frames(protected_only=True))
    data = bytearray(sent.msg.data)
    k = draw(st.integers(0, len(data) - 1))
    data[k] = draw(st.integers(0, 255).filter(lambda b: b != data[k]))
    return can.Message(arbitration_id=sent.msg.arbitration_id, is_extended_id=False,
                       data=bytes(data))
