"""Smoke tests against a real SocketCAN vcan0 (python-can and can-utils).

Skipped where there is no vcan0; ``.ci/socketcan`` runs them inside a VM.  The guest is
slow (TCG emulation), so timeouts are generous and nothing checks wall-clock speed.
"""

from __future__ import annotations

import contextlib
import re
import subprocess
import time

import can
import pytest

pytestmark = pytest.mark.socketcan

RECV_TIMEOUT_S = 10.0


def _recv_matching(bus: can.BusABC, arbitration_id: int, timeout_s: float) -> can.Message | None:
    deadline = time.monotonic() + timeout_s
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and msg.arbitration_id == arbitration_id:
            return msg
    return None


def test_python_can_round_trip_between_two_buses(vcan_channel: str) -> None:
    with (
        can.Bus(interface="socketcan", channel=vcan_channel) as tx,
        can.Bus(interface="socketcan", channel=vcan_channel) as rx,
    ):
        std = can.Message(arbitration_id=0x321, data=b"\x01\x02\x03", is_extended_id=False)
        ext = can.Message(arbitration_id=0x1ABCDE0, data=bytes(range(8)), is_extended_id=True)
        tx.send(std)
        tx.send(ext)

        got_std = _recv_matching(rx, 0x321, RECV_TIMEOUT_S)
        assert got_std is not None, "standard frame not received"
        assert got_std.data == b"\x01\x02\x03"
        assert not got_std.is_extended_id
        assert got_std.channel == vcan_channel

        got_ext = _recv_matching(rx, 0x1ABCDE0, RECV_TIMEOUT_S)
        assert got_ext is not None, "extended frame not received"
        assert got_ext.is_extended_id
        assert got_ext.data == bytes(range(8))

        # The sender does not get its own frames back (receive_own_messages=False).
        assert tx.recv(timeout=0.2) is None


def test_candump_captures_frame_sent_by_python_can(vcan_channel: str, candump: str) -> None:
    proc = subprocess.Popen(
        [candump, "-L", "-n", "1", f"{vcan_channel},1AB:7FF"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        # candump needs a moment to bind; resend until it has seen one frame and exits.
        with can.Bus(interface="socketcan", channel=vcan_channel) as bus:
            msg = can.Message(arbitration_id=0x1AB, data=b"\xca\xfe\x00\x01", is_extended_id=False)
            deadline = time.monotonic() + 30.0
            while proc.poll() is None and time.monotonic() < deadline:
                bus.send(msg)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=0.5)
        out, err = proc.communicate(timeout=10.0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, f"candump failed: {err!r}"
    lines = out.strip().splitlines()
    assert len(lines) == 1, out
    assert re.fullmatch(rf"\(\d+\.\d{{6}}\) {vcan_channel} 1AB#CAFE0001", lines[0]), lines[0]


def test_cansend_frame_received_by_python_can(
    vcan_channel: str, vcan_bus: can.BusABC, cansend: str
) -> None:
    vcan_bus.set_filters([{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}])
    done = subprocess.run(
        [cansend, vcan_channel, "123#DEADBEEF"],
        capture_output=True,
        text=True,
        timeout=30.0,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    msg = _recv_matching(vcan_bus, 0x123, RECV_TIMEOUT_S)
    assert msg is not None, "frame from cansend not received"
    assert msg.data == bytes.fromhex("DEADBEEF")
    assert msg.dlc == 4
    assert not msg.is_extended_id
    assert not msg.is_remote_frame
