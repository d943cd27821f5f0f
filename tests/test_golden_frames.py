"""Golden frames: payloads written down once as bytes and checked by hand against
dbc/inpipe.dbc, beside the round trips of tests/test_dbc.py.

Each frame's bytes were worked out from the DBC's start bit, length, byte order
(all little-endian, ``@1``), sign, factor and offset, and the E2E Profile 1 CRC from
docs/e2e-profile1.md (CRC-8, polynomial 0x1D, initial value 0x00, no final XOR, over the
data ID's low and high byte, then payload bytes 1..n-1). The test decodes the bytes with
cantools directly (no project code) and compares with the values worked out by hand,
checks the CRC byte with an independent CRC-8 and the alive counter nibble, then asks the
project's codec to encode those values to exactly those bytes and to decode them back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import can
import cantools
import pytest

from dbc import DBC_PATH
from tests.helpers import documented_crc


@dataclass(frozen=True)
class Golden:
    name: str
    frame_id: int
    #: Payload, byte 0 first.
    hex: str
    #: Physical values the bytes carry (CRC and AliveCounter included for E2E frames).
    values: dict[str, float]
    #: E2E data ID (the DBC's ``E2E_DataID``); None: an unprotected frame.
    data_id: int | None = None
    #: Values handed to the encoder where they differ from ``values`` (a wrapping count).
    sent: dict[str, float] = field(default_factory=dict)

    @property
    def data(self) -> bytes:
        return bytes.fromhex(self.hex)

    @property
    def counter(self) -> int | None:
        return None if self.data_id is None else int(self.values["AliveCounter"])


GOLDEN = [
    # SIM_Sync (BO_ 16, 8 bytes, no E2E)
    #   SimTime 0|32 unsigned x1e-5 s: 1.5 s -> 150000 = 0x000249F0 -> F0 49 02 00
    #   Cycle 32|32 unsigned: 75 = 0x4B -> 4B 00 00 00
    Golden("SIM_Sync", 0x010, "F0 49 02 00 4B 00 00 00", {"SimTime": 1.5, "Cycle": 75}),
    # HOST_Command (BO_ 80, 5 bytes, data ID 80 = 0x0050)
    #   AliveCounter 8|4 = 3, Request 12|4 = ARM (1) -> byte 1 = 0x13
    #   TargetSpeed 16|16 signed x0.01 mm/s: 50.27 -> 5027 = 0x13A3 -> A3 13
    #   ArmToken 32|8: 42 = 0x2A
    #   CRC-8 over 50 00 13 A3 13 2A = 0x92
    Golden("HOST_Command", 0x050, "92 13 A3 13 2A",
           {"CRC": 0x92, "AliveCounter": 3, "Request": 1, "TargetSpeed": 50.27,
            "ArmToken": 42}, data_id=0x0050),
    # FW_MotorCommand (BO_ 256, 6 bytes, data ID 256 = 0x0100)
    #   AliveCounter = 14 (the last one), Mode 12|4 = DRIVE (1) -> byte 1 = 0x1E
    #   Duty 16|16 signed x0.01 %: -37.5 -> -3750 -> 0x10000 - 3750 = 0xF15A -> 5A F1
    #   SyncCycle 32|16: 4660 = 0x1234 -> 34 12
    #   CRC-8 over 00 01 1E 5A F1 34 12 = 0xA8
    Golden("FW_MotorCommand", 0x100, "A8 1E 5A F1 34 12",
           {"CRC": 0xA8, "AliveCounter": 14, "Mode": 1, "Duty": -37.5, "SyncCycle": 4660},
           data_id=0x0100),
    # PLANT_MotorEncoder (BO_ 384, 7 bytes, data ID 384 = 0x0180)
    #   AliveCounter = 0, bits 12..15 unused -> byte 1 = 0x00
    #   ShaftCount 16|16 wrapping: 70000 sent -> 70000 - 65536 = 4464 = 0x1170 -> 70 11
    #   MotorCurrent 32|16 signed x0.001 A: -1.25 -> -1250 -> 0xFB1E -> 1E FB
    #   SupplyVoltage 48|8 unsigned x0.2 V: 24.0 -> 120 = 0x78
    #   CRC-8 over 80 01 00 70 11 1E FB 78 = 0x25
    Golden("PLANT_MotorEncoder", 0x180, "25 00 70 11 1E FB 78",
           {"CRC": 0x25, "AliveCounter": 0, "ShaftCount": 4464, "MotorCurrent": -1.25,
            "SupplyVoltage": 24.0}, data_id=0x0180, sent={"ShaftCount": 70000}),
    # PLANT_ImuGyro (BO_ 386, 8 bytes, data ID 386 = 0x0182)
    #   AliveCounter = 2 -> byte 1 = 0x02
    #   GyroX 16|16 signed x0.0001 rad/s: 0.1234 -> 1234 = 0x04D2 -> D2 04
    #   GyroY: -0.0001 -> -1 -> FF FF;  GyroZ: 3.2767 (its maximum) -> 0x7FFF -> FF 7F
    #   CRC-8 over 82 01 02 D2 04 FF FF FF 7F = 0x09
    Golden("PLANT_ImuGyro", 0x182, "09 02 D2 04 FF FF FF 7F",
           {"CRC": 0x09, "AliveCounter": 2, "GyroX": 0.1234, "GyroY": -0.0001,
            "GyroZ": 3.2767}, data_id=0x0182),
    # FW_Heartbeat (BO_ 512, 5 bytes, data ID 512 = 0x0200)
    #   AliveCounter = 7, AckRequest 12|4 = ARM (1) -> byte 1 = 0x17
    #   State 16|8 = FAULT (5), Fault 24|8 = HOST_TIMEOUT (2), ArmToken 32|8 = 165 = 0xA5
    #   CRC-8 over 00 02 17 05 02 A5 = 0xDC
    Golden("FW_Heartbeat", 0x200, "DC 17 05 02 A5",
           {"CRC": 0xDC, "AliveCounter": 7, "AckRequest": 1, "State": 5, "Fault": 2,
            "ArmToken": 165}, data_id=0x0200),
    # FW_Status (BO_ 513, 8 bytes, data ID 513 = 0x0201)
    #   AliveCounter = 9, Clamped bit 12 = 1, FaultLatched bit 13 = 0 -> byte 1 = 0x19
    #   TargetSpeed 16|16 signed x0.01: 100.0 -> 10000 = 0x2710 -> 10 27
    #   MeasuredSpeed 32|16 signed x0.01: -0.5 -> -50 -> 0xFFCE -> CE FF
    #   RejectedFrames 48|16: 300 = 0x012C -> 2C 01
    #   CRC-8 over 01 02 19 10 27 CE FF 2C 01 = 0x76
    Golden("FW_Status", 0x201, "76 19 10 27 CE FF 2C 01",
           {"CRC": 0x76, "AliveCounter": 9, "Clamped": 1, "FaultLatched": 0,
            "TargetSpeed": 100.0, "MeasuredSpeed": -0.5, "RejectedFrames": 300},
           data_id=0x0201),
    # FW_OdometryEstimate (BO_ 522, 8 bytes, data ID 522 = 0x020A)
    #   AliveCounter = 5 -> byte 1 = 0x05
    #   Distance 16|24 signed x0.01 mm: -1234.56 -> -123456 -> 0x1000000 - 0x01E240
    #     = 0xFE1DC0 -> C0 1D FE
    #   Speed 40|16 signed x0.01 mm/s: 49.87 -> 4987 = 0x137B -> 7B 13; byte 7 unused: 00
    #   CRC-8 over 0A 02 05 C0 1D FE 7B 13 00 = 0x6A
    Golden("FW_OdometryEstimate", 0x20A, "6A 05 C0 1D FE 7B 13 00",
           {"CRC": 0x6A, "AliveCounter": 5, "Distance": -1234.56, "Speed": 49.87},
           data_id=0x020A),
    # FW_MapEvent (BO_ 525, 8 bytes, data ID 525 = 0x020D)
    #   AliveCounter = 1, Event 12|4 = UNKNOWN_BEND (3) -> byte 1 = 0x31
    #   EventSeq 16|8 = 200 = 0xC8, Segment 24|8 = 1
    #   Correction 32|16 signed x0.01 mm: -12.34 -> -1234 -> 0xFB2E -> 2E FB
    #   FixStd 48|16 unsigned x0.01 mm: 5.0 -> 500 = 0x01F4 -> F4 01
    #   CRC-8 over 0D 02 31 C8 01 2E FB F4 01 = 0x23
    Golden("FW_MapEvent", 0x20D, "23 31 C8 01 2E FB F4 01",
           {"CRC": 0x23, "AliveCounter": 1, "Event": 3, "EventSeq": 200, "Segment": 1,
            "Correction": -12.34, "FixStd": 5.0}, data_id=0x020D),
    # SIM_TruthBody (BO_ 1792, 6 bytes, no E2E)
    #   Position 0|24 unsigned x0.01 mm: 12345.67 -> 1234567 = 0x12D687 -> 87 D6 12
    #   Speed 24|16 signed x0.01 mm/s: -5.5 -> -550 -> 0xFDDA -> DA FD
    #   Segment 40|8 = 2
    Golden("SIM_TruthBody", 0x700, "87 D6 12 DA FD 02",
           {"Position": 12345.67, "Speed": -5.5, "Segment": 2}),
]

def _load_dbc() -> cantools.database.can.Database:
    db = cantools.database.load_file(str(DBC_PATH), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


_DB = _load_dbc()


def _decode(frame_id: int, data: bytes, choices: bool) -> dict[str, Any]:
    """cantools' own decoding of a payload (choice names with ``choices``)."""
    out = _DB.decode_message(frame_id, data, decode_choices=choices)
    assert isinstance(out, dict)
    return out


def _approx(values: dict[str, float]) -> dict[str, object]:
    return {k: pytest.approx(v, rel=1e-12, abs=1e-12) for k, v in values.items()}


@pytest.mark.parametrize("golden", GOLDEN, ids=[g.name for g in GOLDEN])
def test_cantools_reads_the_hand_worked_values(golden: Golden):
    """The DBC itself (through cantools, no project code) gives the values worked out by
    hand; the CRC byte is the documented CRC-8, the counter is byte 1's low nibble."""
    message = _DB.get_message_by_name(golden.name)
    assert message.frame_id == golden.frame_id
    assert len(golden.data) == message.length
    assert _decode(golden.frame_id, golden.data, choices=False) == _approx(golden.values)
    assert message.dbc is not None
    attribute = message.dbc.attributes.get("E2E_DataID")
    assert (None if attribute is None else attribute.value) == golden.data_id
    if golden.data_id is not None:
        assert golden.data[0] == documented_crc(golden.data_id, golden.data)
        assert golden.data[1] & 0x0F == golden.counter


@pytest.mark.parametrize("golden", GOLDEN, ids=[g.name for g in GOLDEN])
def test_codec_encodes_exactly_the_golden_bytes_and_decodes_them(codec, golden: Golden):
    signals = {k: v for k, v in golden.values.items() if k not in ("CRC", "AliveCounter")}
    assert codec.encode(golden.name, {**signals, **golden.sent}, golden.counter) == \
        golden.data
    d = codec.decode(can.Message(arbitration_id=golden.frame_id, is_extended_id=False,
                                 data=golden.data))
    assert d.name == golden.name and d.counter == golden.counter
    assert dict(d.signals) == _approx(golden.values)


def test_the_golden_enums_read_as_the_dbc_names_them(codec):
    by_name = {g.name: g for g in GOLDEN}
    beat = _decode(0x200, by_name["FW_Heartbeat"].data, choices=True)
    assert (str(beat["State"]), str(beat["Fault"]), str(beat["AckRequest"])) == (
        "FAULT", "HOST_TIMEOUT", "ARM")
    event = codec.decode(can.Message(arbitration_id=0x20D, is_extended_id=False,
                                     data=by_name["FW_MapEvent"].data))
    assert codec.value_text("FW_MapEvent", "Event", event.signals["Event"]) == "UNKNOWN_BEND"
    command = _decode(0x100, by_name["FW_MotorCommand"].data, choices=True)
    assert str(command["Mode"]) == "DRIVE"
