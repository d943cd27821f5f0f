"""``inpipe monitor``: decodes a live bus, never transmits."""

from __future__ import annotations

import io

import can

from dbc import E2EState
from hil.buses import fresh_virtual_channel, open_bus
from hil.cli.monitor import monitor
from tests.test_cli import inpipe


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


def test_monitor_bad_arguments_one_line(tmp_path):
    out = inpipe("monitor", "--interface", "nosuchbus", cwd=tmp_path)
    assert out.returncode == 1 and "cannot open CAN bus" in out.stderr
    assert "Traceback" not in out.stderr
    out = inpipe("monitor", "--interface", "virtual", "--count", "0", cwd=tmp_path)
    assert out.returncode == 1 and "--count must be positive" in out.stderr
