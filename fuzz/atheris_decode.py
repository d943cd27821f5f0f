"""Coverage-guided fuzzing of the frame decoder with atheris (optional; not run in CI).

    pip install atheris
    python fuzz/atheris_decode.py -atheris_runs=1000000

The first input bytes choose the ID (any of ours or any 11/29-bit ID), the flags and the
DLC; the rest is the payload. Anything but a :class:`Decoded` or a ``FrameError`` is a
finding.
"""

from __future__ import annotations

import sys

import can

from dbc import Decoded, load_codec
from inpipe.errors import FrameError

CODEC = load_codec()
IDS = sorted(m.frame_id for m in CODEC.messages)


def one_input(data: bytes) -> None:
    if len(data) < 3:
        return
    head, flags, payload = data[:2], data[2], data[3:11]
    extended = bool(flags & 0x01)
    if flags & 0x02:
        frame_id = IDS[head[0] % len(IDS)]
    else:
        frame_id = int.from_bytes(head, "big") & (0x1FFFFFFF if extended else 0x7FF)
    msg = can.Message(arbitration_id=frame_id, is_extended_id=extended,
                      is_error_frame=bool(flags & 0x04), is_remote_frame=bool(flags & 0x08),
                      data=b"" if flags & 0x08 else payload)
    try:
        result = CODEC.decode(msg)
    except FrameError:
        return
    assert isinstance(result, Decoded)


def main() -> None:
    import atheris  # optional dependency

    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
