"""The wire format: ``inpipe.dbc`` and the thin layer that loads it.

Nothing outside this package knows a byte layout. Everyone else speaks in message and
signal names (as written in the DBC) and physical values; :class:`Codec` turns those into
``can.Message`` objects and back, adding and checking the AUTOSAR E2E Profile 1 CRC and
alive counter where the DBC says a message is protected (attribute ``E2E_DataID``).
"""

from dbc.codec import (
    DBC_PATH,
    Codec,
    Decoded,
    E2EState,
    MessageInfo,
    Unwrap,
    frame_bits_worst_case,
    load_codec,
)

__all__ = [
    "DBC_PATH",
    "Codec",
    "Decoded",
    "E2EState",
    "MessageInfo",
    "Unwrap",
    "frame_bits_worst_case",
    "load_codec",
]
