"""Watchdogs: host silence, sensor silence, foreign traffic, SYNC loss, bus errors,
babbling. Each drives the firmware by hand (tests/fakes.py) in simulated time."""

from __future__ import annotations

import itertools

import can
import pytest

from firmware_model import Fault, State
from firmware_model.safety import CAN_ERR_BUSOFF
from tests.fakes import Driver


class ManualClock:
    def __init__(self) -> None:
        self.t = 100.0

    def now(self) -> float:
        return self.t


@pytest.fixture
def drv(codec):
    d = Driver(codec)
    d.host("ARM", 50.0)
    for k in range(30):
        if k % 2 == 0:
            d.host("NONE", 50.0)
        d.cycle_frames(160)
    assert d.fw.state is State.RUNNING
    return d


def left_running_at(drv, cycles, each=None):
    """Run ``cycles`` cycles (``each(k)`` before each); firmware time it left RUNNING."""
    for k in range(cycles):
        if each is not None:
            each(k)
        drv.cycle_frames(160)
        if drv.fw.state is not State.RUNNING:
            return drv.fw.now
    return None


def test_host_silence_stop_within_timeout_plus_period_and_latched(drv):
    last = drv.fw.last_host_command_s
    stop = left_running_at(drv, 20)  # sensors keep coming, no host frames
    assert stop is not None and stop - last <= 0.1 + drv.period + 1e-9
    assert stop - last > 0.1 - 1e-9  # not before the timeout either
    assert drv.fw.fault is Fault.HOST_TIMEOUT
    # the host returns (after its silence its counter resynchronises on the third
    # consecutive frame) and asks to arm: refused, the fault stays latched until CLEAR
    for k in range(40):
        drv.host("ARM" if k % 2 else "NONE", 50.0)
        drv.cycle_frames(0)
    assert drv.fw.state is State.FAULT and drv.fw.fault is Fault.HOST_TIMEOUT
    drv.host("CLEAR", 0.0)
    drv.cycle_frames(0)
    assert drv.fw.state is State.IDLE and drv.fw.fault is Fault.NONE


def test_stop_ramps_the_reference_down(drv):
    refs = []
    for _ in range(20):
        drv.cycle_frames(160)
        refs.append(drv.fw.speed_ref_mm_s)
    assert refs[-1] == 0.0
    assert all(b <= a + 1e-12 for a, b in itertools.pairwise(refs))


def test_sensor_silence_stop_within_200ms(drv, codec):
    t0 = drv.fw.now  # last cycle with an encoder frame
    stop = None
    for k in range(20):
        if k % 2 == 0:
            drv.host("NONE", 50.0)
        drv.cycle_frames(160, sensors=False)
        if drv.fw.state is not State.RUNNING:
            stop = drv.fw.now
            break
    assert stop is not None and stop - t0 <= 0.2
    assert drv.fw.fault is Fault.SENSOR_TIMEOUT


def _foreign_traffic(drv, codec):
    bad = drv.host("NONE", 50.0)  # a host command with a broken CRC
    drv.bus.inbox.pop()
    data = bytearray(bad.data)
    data[0] ^= 0xFF
    drv.bus.inbox.extend([
        can.Message(arbitration_id=bad.arbitration_id, data=bytes(data), is_extended_id=False),
        can.Message(arbitration_id=0x123, data=b"\x01\x02", is_extended_id=False),
        can.Message(arbitration_id=bad.arbitration_id, data=bad.data[:3],
                    is_extended_id=False),
        can.Message(arbitration_id=bad.arbitration_id, is_extended_id=True, data=bad.data),
        can.Message(arbitration_id=bad.arbitration_id, is_remote_frame=True,
                    is_extended_id=False, dlc=4),
        codec.message("FW_Heartbeat", {"State": 3, "Fault": 0, "AckRequest": 0,
                                        "ArmToken": 1}, drv.plant_e2e),
    ])


def test_foreign_traffic_does_not_feed_host_watchdog(drv, codec):
    last = drv.fw.last_host_command_s
    stop = left_running_at(drv, 20, each=lambda k: _foreign_traffic(drv, codec))
    assert drv.fw.last_host_command_s == last
    assert stop is not None and stop - last <= 0.12 + 1e-9
    assert drv.fw.fault is Fault.HOST_TIMEOUT


def test_sync_loss_stops_the_firmware(codec):
    d = Driver(codec)
    clock = ManualClock()
    d.lockstep.watch_clock = clock
    d.host("ARM", 50.0)
    for k in range(20):
        if k % 2 == 0:
            d.host("NONE", 50.0)
        d.cycle_frames(160)
        clock.t += 0.02
    assert d.fw.state is State.RUNNING
    d.lockstep.check_timeouts(clock.t + 0.2)  # within the timeout: nothing
    assert d.fw.state is State.RUNNING
    before = len(d.bus.sent)
    d.lockstep.check_timeouts(clock.t + 0.3)
    assert d.fw.state is State.FAULT and d.fw.fault is Fault.SYNC_TIMEOUT
    cmd = d.decoded(d.bus.sent[before:], "FW_MotorCommand")
    assert cmd and cmd[-1]["Mode"] == 0 and cmd[-1]["Duty"] == 0.0


def test_sync_timeout_needs_a_watch_clock(drv):
    drv.lockstep.check_timeouts(1e9)  # never saw a SYNC on a clock: nothing to judge
    assert drv.fw.state is State.RUNNING


def test_bus_off_error_frame_is_a_bus_error(drv):
    drv.bus.inbox.append(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True,
                                     data=bytes(8)))
    drv.host("NONE", 50.0)
    drv.cycle_frames(160)
    assert drv.fw.fault is Fault.BUS_ERROR and drv.fw.state is not State.RUNNING


def test_few_error_frames_tolerated_many_are_a_bus_error(drv):
    err = can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8))
    for k in range(4):
        drv.bus.inbox.append(err)
        if k % 2 == 0:
            drv.host("NONE", 50.0)
        drv.cycle_frames(160)
    assert drv.fw.state is State.RUNNING
    drv.bus.inbox.append(err)
    drv.host("NONE", 50.0)
    drv.cycle_frames(160)
    assert drv.fw.fault is Fault.BUS_ERROR


def test_babbling_detected_stops_recovers_only_on_clear(drv):
    flood = can.Message(arbitration_id=0x000, data=bytes(8), is_extended_id=False)
    t0 = drv.fw.now
    stop = None
    for k in range(50):  # 1 s at 3000 frames/s: 60 frames each period
        drv.bus.inbox.extend([flood] * 60)
        if k % 2 == 0:
            drv.host("NONE", 50.0)
        drv.cycle_frames(160)
        if stop is None and drv.fw.state is not State.RUNNING:
            stop = drv.fw.now
    assert stop is not None and stop - t0 <= 0.1 + 1e-9  # 4 periods fill the window
    assert drv.fw.fault is Fault.BABBLING and drv.fw.state is State.FAULT
    for _ in range(20):  # flood over, host asks to arm: still latched
        drv.host("ARM", 50.0)
        drv.cycle_frames(0)
    assert drv.fw.state is State.FAULT
    drv.host("CLEAR", 0.0)
    drv.cycle_frames(0)
    drv.host("ARM", 50.0)
    drv.cycle_frames(0)
    assert drv.fw.state is State.RUNNING and drv.fw.fault is Fault.NONE


def test_normal_traffic_is_not_babbling(drv):
    for _ in range(50):
        drv.host("NONE", 50.0)
        drv.cycle_frames(160)
    assert drv.fw.state is State.RUNNING


def test_send_refused_by_the_interface_is_bus_error(codec):
    """Bus-off reported by ``send`` (python-can raises CanOperationError): the firmware
    goes to its safe state with BUS_ERROR instead of crashing its loop."""
    drv = Driver(codec)
    drv.host("ARM", 50.0)
    for k in range(70):
        if k % 2 == 0:
            drv.host("NONE", 50.0)
        drv.cycle_frames(160)
    assert drv.fw.state is State.RUNNING

    def refuse(msg, timeout=None):
        raise can.CanOperationError("bus-off")

    drv.bus.send = refuse  # type: ignore[method-assign]
    drv.host("NONE", 50.0)
    drv.cycle_frames(160)
    assert drv.fw.fault is Fault.BUS_ERROR
    assert drv.fw.state in (State.STOPPING, State.FAULT)
    assert drv.fw.counters.send_errors > 0
