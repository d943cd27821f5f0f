"""``inpipe monitor``: decodes a live bus, never transmits."""

from __future__ import annotations

import io

import can
import pytest

from dbc import E2EState
from hil.buses import fresh_virtual_channel, open_bus
from hil.cli.monitor import monitor
from tests.helpers import one_line_error


class NoSendBus(can.BusABC):
    """Wraps a bus and fails the test if anything is sent through it."""

    def __init__(self, inner: can.BusABC) -> None:
        self.inner = inner
        super().__init__(channel="nosend")

    def send(self, msg, timeout=None):
        raise AssertionError("monitor transmitted a frame")

    def _recv_internal(self, timeout):
        return self.inner.recv(timeout), False


def test_monitor_decodes_and_never_sends(codec, tmp_path):
    channel = fresh_virtual_channel()
    sender = open_bus("virtual", channel)
    listener = NoSendBus(open_bus("virtual", channel))
    e2e = E2EState()
    try:
        sender.send(codec.message("HOST_Command",
                                  {"Request": 1, "TargetSpeed": 42.0, "ArmToken": 0}, e2e))
        sender.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        out = io.StringIO()
        seen = monitor(listener, codec, out, count=2)
    finally:
        sender.shutdown()
        listener.inner.shutdown()
    lines = out.getvalue().splitlines()
    assert seen == 2
    assert "HOST_Command" in lines[0] and "TargetSpeed=42" in lines[0]
    assert "unknown frame ID 0x123" in lines[1]


def test_monitor_bad_arguments_one_line(capsys):
    err = one_line_error(capsys, ["monitor", "--interface", "nosuchbus"])
    assert "cannot open CAN bus" in err
    err = one_line_error(capsys, ["monitor", "--interface", "virtual", "--count", "0"])
    assert "--count must be positive" in err


def heartbeats(codec, n, e2e=None):
    e2e = e2e or E2EState()
    return [codec.message("FW_Heartbeat", {"State": 3, "Fault": 0, "AckRequest": 0,
                                           "ArmToken": 1}, e2e) for _ in range(n)]


def test_table_rows_values_units_rate_age_and_e2e_errors(codec):
    from hil.analysis.monitor import MonitorTable

    table = MonitorTable(codec)
    e2e = E2EState()
    for k, msg in enumerate(heartbeats(codec, 11, e2e)):  # every 0.1 s for 1 s
        table.update(msg, now_s=10.0 + 0.1 * k)
    enc = codec.message("PLANT_MotorEncoder", {"ShaftCount": 7, "MotorCurrent": 1.25,
                                               "SupplyVoltage": 24.0}, e2e)
    table.update(enc, now_s=11.0)
    bad = can.Message(arbitration_id=enc.arbitration_id, is_extended_id=False,
                      data=bytes([enc.data[0] ^ 0x01]) + bytes(enc.data[1:]))
    table.update(bad, now_s=11.0)
    skipped = heartbeats(codec, 3, e2e)[-1]  # counter jumps by 3 after the last one...
    for _ in range(3):
        skipped = codec.message("FW_Heartbeat", {"State": 5, "Fault": 2, "AckRequest": 0,
                                                 "ArmToken": 1}, e2e)
    table.update(skipped, now_s=11.1)  # ... 7 frames later: beyond the counter check
    rows = {row.name: row for row in table.seen()}
    hb = rows["FW_Heartbeat"]
    assert hb.count == 12
    assert hb.values == "AckRequest=NONE, State=FAULT, Fault=HOST_TIMEOUT, ArmToken=1"
    assert hb.e2e_errors == 1 and "alive counter" in hb.last_error
    assert hb.rate_hz(11.2) == pytest.approx(10.0, rel=0.01)
    assert hb.rate_hz(20.0) == 0.0  # stopped
    assert hb.age_s(11.5) == pytest.approx(0.4)
    motor = rows["PLANT_MotorEncoder"]
    assert motor.count == 2 and motor.e2e_errors == 1 and "CRC" in motor.last_error
    assert rows["SIM_Sync"].count == 0 and rows["SIM_Sync"].age_s(11.0) is None
    assert table.seen()[-1].last_seen_s is None  # unseen messages last


def test_table_filters_by_message_and_node(codec):
    from hil.analysis.monitor import MessageFilter, MonitorTable

    only = MessageFilter.from_options(codec, ["HOST_Command"], ["PLANT"])
    table = MonitorTable(codec, only)
    assert {r.name for r in table.rows.values()} == {
        "HOST_Command", *(i.name for i in codec.messages if "PLANT" in i.senders)}
    assert not table.update(heartbeats(codec, 1)[0], 0.0)  # FW's: filtered out
    unknown = can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False)
    assert not table.update(unknown, 0.0)
    assert table.frames == 0
    everything = MonitorTable(codec)
    assert everything.update(unknown, 0.0)
    assert any(r.name == "(unknown 0x123)" for r in everything.seen())


@pytest.mark.parametrize(("option", "needle"), [
    (["--message", "FW_Nope"], "--message FW_Nope: no such message"),
    (["--node", "ROBOT"], "--node ROBOT: no node sends"),
])
def test_monitor_bad_filters_one_line(capsys, option, needle):
    err = one_line_error(capsys, ["monitor", "--interface", "virtual", "--count", "1",
                                  *option])
    assert needle in err


def test_live_table_on_a_virtual_bus(codec):
    from rich.console import Console

    from hil.analysis.monitor import MessageFilter
    from hil.cli.monitor import monitor_table

    channel = fresh_virtual_channel()
    sender = open_bus("virtual", channel)
    listener = NoSendBus(open_bus("virtual", channel))
    screen = io.StringIO()
    try:
        for msg in heartbeats(codec, 4):
            sender.send(msg)
        sender.send(codec.message("SIM_Sync", {"SimTime": 1.5, "Cycle": 75}))
        table = monitor_table(listener, codec, Console(file=screen, width=160),
                              count=5, keep=MessageFilter(nodes=frozenset({"FW"})))
    finally:
        sender.shutdown()
        listener.inner.shutdown()
    assert table.frames == 4  # SIM_Sync (PLANT's) filtered out
    text = screen.getvalue()
    assert "FW_Heartbeat" in text and "State=RUNNING" in text and "SIM_Sync" not in text


def test_a_frame_after_a_pause_is_not_an_e2e_error(codec):
    """The firmware's final BRAKE command comes after SIM_Sync stopped (a pause longer
    than the counter's range): not an error; a replayed older frame is."""
    from hil.analysis.monitor import MonitorTable

    table = MonitorTable(codec)
    e2e = E2EState()
    beats = heartbeats(codec, 20, e2e)
    for k, msg in enumerate(beats[:10]):  # FW_Heartbeat every 0.1 s
        table.update(msg, now_s=0.1 * k)
    table.update(beats[10], now_s=0.9 + 5.0)  # after 5 s of silence
    table.update(beats[11], now_s=6.0)
    assert table.rows[beats[0].arbitration_id].e2e_errors == 0
    table.update(beats[3], now_s=6.1)  # an old frame again
    row = table.rows[beats[0].arbitration_id]
    assert row.e2e_errors == 1 and "stale" in row.last_error


def test_the_monitors_log_names_the_bus_channel(codec, tmp_path):
    """Frames without a channel of their own (udp_multicast, virtual) are logged with the
    bus's channel, not python-can's candump default vcan0."""
    from hil.analysis.logfiles import LogWriter
    from hil.buses import channel_name

    channel = fresh_virtual_channel()
    bus = open_bus("virtual", channel)
    try:
        assert channel_name(bus, None) == channel
        assert channel_name(bus, "239.74.163.2") == "239.74.163.2"
    finally:
        bus.shutdown()
    log = LogWriter(tmp_path / "mon.log", epoch_s=0.0, channel=channel)
    msg = heartbeats(codec, 1)[0]
    msg.channel = None
    log.on_message_received(msg)
    log.stop()
    assert (tmp_path / "mon.log").read_text().split()[1] == channel
