"""Shared hypothesis strategies for the fuzz tests (tests/test_fuzz_*.py)."""

from __future__ import annotations

import can
from hypothesis import strategies as st

from dbc import load_codec

_codec = load_codec()
KNOWN_IDS = sorted(m.frame_id for m in _codec.messages)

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
              if name not in ("CRC", "AliveCounter")}
    counter = draw(st.integers(0, 14)) if info.protected else None
    try:
        data = bytearray(_codec.encode(info.name, values, counter))
    except ValueError:
        data = bytearray(info.length)
    if data and draw(st.integers(0, 3)) == 0:
        data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
    return can.Message(arbitration_id=info.frame_id, is_extended_id=False, data=bytes(data))


frames = st.one_of(raw_frames(), protected_frames())
frame_lists = st.lists(frames, max_size=40)
