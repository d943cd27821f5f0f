"""The DBC file: structure, E2E layout, round trips, bus load."""

from __future__ import annotations

import math

import can
import cantools
import pytest

from dbc import DBC_PATH, Codec, E2EState, frame_bits_worst_case
from inpipe.errors import ConfigError, FrameError

MAX_LOAD_PERCENT = 30.0
BITRATE = 500_000


def test_cantools_dump_works(capsys, monkeypatch):
    """``cantools dump dbc/inpipe.dbc`` (cantools' own command, in process)."""
    monkeypatch.setattr("sys.argv", ["cantools", "dump", str(DBC_PATH)])
    cantools._main()
    out = capsys.readouterr().out
    assert "HOST_Command" in out and "SIM_Sync" in out


def test_nodes_and_required_messages(codec: Codec):
    assert set(codec.db.nodes[i].name for i in range(len(codec.db.nodes))) == {
        "HOST", "FW", "PLANT"}
    names = {m.name for m in codec.messages}
    for required in ("HOST_Command", "FW_Heartbeat", "FW_Status", "FW_MotorCommand",
                     "PLANT_MotorEncoder", "PLANT_TrackEncoders", "PLANT_ImuGyro",
                     "PLANT_ImuAccel", "PLANT_Springs", "SIM_Sync", "SIM_TruthBody"):
        assert required in names


def test_every_message_has_sender_receivers_cycle_time(codec: Codec):
    """Every message has one sender and receivers; every cyclic one a cycle time, and
    only the simulation's event frame (GenMsgSendType Event) none."""
    for info in codec.messages:
        assert len(info.senders) == 1, info.name
        assert info.receivers, info.name
        if codec.db.get_message_by_name(info.name).send_type == "Event":
            assert info.cycle_time_s is None and info.sim_only, info.name
        else:
            assert info.cycle_time_s is not None and info.cycle_time_s > 0, info.name


def test_signals_fit_and_do_not_overlap(codec: Codec):
    for message in codec.db.messages:
        used: set[int] = set()
        for sig in message.signals:
            assert sig.byte_order == "little_endian", (message.name, sig.name)
            bits = set(range(sig.start, sig.start + sig.length))
            assert max(bits) < 8 * message.length, (message.name, sig.name)
            assert not used & bits, f"{message.name}.{sig.name} overlaps"
            used |= bits


def test_signals_have_ranges_and_units_or_choices(codec: Codec):
    """Every physical signal has a unit (``cantools plot`` labels its axis with it; a
    fraction such as a slip is "1"); counts, checksums, flags and tokens have none."""
    unitless = {"CRC", "AliveCounter", "Cycle", "Segment", "SyncCycle", "Clamped",
                "FaultLatched", "ArmToken"}
    for message in codec.db.messages:
        for sig in message.signals:
            assert sig.minimum is not None and sig.maximum is not None, sig.name
            assert sig.unit or sig.choices or sig.name in unitless, (message.name, sig.name)
            if sig.name in unitless:
                assert sig.scale == 1 and sig.offset == 0 and not sig.unit, sig.name


def test_enums_have_value_tables(codec: Codec):
    assert codec.choices("HOST_Command", "Request")[1] == "ARM"
    assert set(codec.choices("FW_Heartbeat", "State").values()) >= {
        "BOOT", "IDLE", "ARMED", "RUNNING", "STOPPING", "FAULT"}
    assert codec.choices("FW_Heartbeat", "Fault")[0] == "NONE"
    assert codec.choices("FW_MotorCommand", "Mode") == {0: "BRAKE", 1: "DRIVE"}


def test_protected_messages_use_p01_layout(codec: Codec):
    protected = [i for i in codec.messages if i.protected]
    assert {i.name for i in protected} >= {"HOST_Command", "FW_MotorCommand",
                                           "PLANT_MotorEncoder", "PLANT_TrackEncoders",
                                           "PLANT_ImuGyro", "PLANT_ImuAccel", "PLANT_Springs"}
    ids = [i.e2e_data_id for i in protected]
    assert len(set(ids)) == len(ids), "each protected message needs its own data ID"
    for info in protected:
        msg = codec.db.get_message_by_name(info.name)
        crc = msg.get_signal_by_name("CRC")
        counter = msg.get_signal_by_name("AliveCounter")
        assert (crc.start, crc.length) == (0, 8)
        assert (counter.start, counter.length) == (8, 4)


def test_round_trip_and_counter(codec: Codec):
    e2e = E2EState()
    counters = []
    for k in range(20):
        msg = codec.message("HOST_Command",
                            {"Request": 1, "TargetSpeed": 50.27, "ArmToken": 0}, e2e)
        d = codec.decode(msg)
        assert d.signals["TargetSpeed"] == pytest.approx(50.27)
        counters.append(d.counter)
        assert d.counter == k % 15
    assert max(c for c in counters if c is not None) == 14


def test_bad_crc_and_length_rejected(codec: Codec):
    msg = codec.message("PLANT_TrackEncoders", {"CountA": 1, "CountB": 2, "CountC": 3},
                        E2EState())
    for bit in range(64):
        data = bytearray(msg.data)
        data[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(FrameError):
            codec.decode(can.Message(arbitration_id=msg.arbitration_id, data=data,
                                     is_extended_id=False))
    with pytest.raises(FrameError, match="length"):
        codec.decode(can.Message(arbitration_id=msg.arbitration_id, data=msg.data[:7],
                                 is_extended_id=False))
    with pytest.raises(FrameError, match="unknown"):
        codec.decode(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))


def test_wrapping_counts_and_saturation(codec: Codec):
    msg = codec.message("PLANT_TrackEncoders", {"CountA": 65536 + 5, "CountB": -1,
                                                "CountC": 7}, E2EState())
    d = codec.decode(msg)
    assert (d.signals["CountA"], d.signals["CountB"]) == (5, 65535)
    msg = codec.message("PLANT_MotorEncoder", {"ShaftCount": 0, "MotorCurrent": 99.0,
                                               "SupplyVoltage": 24.0}, E2EState())
    assert codec.decode(msg).signals["MotorCurrent"] == pytest.approx(30.0)


def test_frame_bits_worst_case():
    # 8-byte standard frame: 111 bits + 24 stuff bits (Davis et al. 2007)
    assert frame_bits_worst_case(8) == 135
    assert frame_bits_worst_case(0) == 55


def worst_case_load_percent(codec: Codec, include_sim_only: bool = True) -> float:
    bits_per_s = sum(frame_bits_worst_case(i.length) / i.cycle_time_s
                     for i in codec.messages
                     if i.cycle_time_s and (include_sim_only or not i.sim_only))
    return bits_per_s / BITRATE * 100.0


def test_worst_case_bus_load_at_most_30_percent(codec: Codec):
    total = worst_case_load_percent(codec)
    robot_only = worst_case_load_percent(codec, include_sim_only=False)
    assert robot_only < total <= MAX_LOAD_PERCENT


def test_bad_dbc_path_is_config_error(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        Codec(tmp_path / "missing.dbc")
    bad = tmp_path / "bad.dbc"
    bad.write_text("BO_ this is not a dbc\n")
    with pytest.raises(ConfigError, match="invalid DBC"):
        Codec(bad)


def test_distances_wrap_on_the_wire_and_unwrap_to_the_run(codec):
    """Positions and distances past the 24-bit range (167.77 m at 0.01 mm) wrap on the
    wire (the DBC's Wrapping attribute) instead of saturating, and receivers unwrap them:
    a 1 km traverse keeps its figures. In range, the bytes are as before."""
    from dbc import E2EState, Unwrap

    span = codec.wrap_span("SIM_TruthBody", "Position")
    assert span == pytest.approx(167772.16)
    assert codec.message("SIM_TruthBody", {"Position": 1234.56, "Speed": 0.0,
                                           "Segment": 0}).data == \
        codec.encode("SIM_TruthBody", {"Position": 1234.56, "Speed": 0.0, "Segment": 0})
    unwrap, e2e = Unwrap(codec.wrap_span("FW_OdometryEstimate", "Distance")), E2EState()
    back = Unwrap(span)
    for k in range(0, 1_000_000, 25_000):  # a metre per 40 frames, both signals
        true = float(k) + 0.25
        position = codec.decode(codec.message(
            "SIM_TruthBody", {"Position": true, "Speed": 50.0, "Segment": 1}))
        distance = codec.decode(codec.message(
            "FW_OdometryEstimate", {"Distance": true - 500.0, "Speed": 50.0}, e2e))
        assert back(float(position.signals["Position"])) == pytest.approx(true, abs=0.006)
        assert unwrap(float(distance.signals["Distance"])) == pytest.approx(true - 500.0,
                                                                          abs=0.006)
    assert back.laps == 5 and unwrap.laps == 6


@pytest.mark.parametrize("value", [1e300, -1e300, 167772.16 * 7, -167772.16, 2.0 ** 60,
                                   math.inf, -math.inf])
def test_a_wrapping_distance_of_any_size_encodes(codec, value):
    data = codec.encode("SIM_TruthBody", {"Position": value, "Speed": 0.0, "Segment": 0})
    position = codec.decode(can.Message(arbitration_id=0x700, data=data,
                                        is_extended_id=False)).signals["Position"]
    assert 0.0 <= float(position) <= 167772.15
