"""Firmware model: state machine, clamping, ramps, speed control output, E2E rejection
(the watchdogs: tests/test_watchdogs.py)."""

from __future__ import annotations

import can
import pytest

from firmware_model import Fault, State
from tests.fakes import Driver


@pytest.fixture
def drv(codec):
    return Driver(codec)


def run_cycles(drv, n, host_every=2, target=50.0, shaft_step=160):
    frames = []
    for k in range(n):
        if host_every and k % host_every == 0:
            drv.host("NONE", target)
        frames += drv.cycle_frames(shaft_step)
    return frames


def test_boot_idle_arm_run(drv):
    drv.cycle_frames()
    assert drv.fw.state is State.IDLE
    drv.host("ARM", 50.0)
    drv.cycle_frames()
    assert drv.fw.state is State.RUNNING
    frames = run_cycles(drv, 10, shaft_step=0)  # a stalled shaft: the PI drives harder
    cmds = drv.decoded(frames, "FW_MotorCommand")
    assert all(c["Mode"] == 1 for c in cmds)
    duties = [c["Duty"] for c in cmds]
    assert duties[-1] > duties[0] > 0.0
    assert max(duties) <= drv.fw.config.duty_limit * 100.0 + 1e-9
    assert [c["SyncCycle"] for c in cmds] == list(range(2, 12))


def test_target_without_arm_does_nothing(drv):
    frames = run_cycles(drv, 10)
    assert drv.fw.state is State.IDLE
    assert all(c["Mode"] == 0 for c in drv.decoded(frames, "FW_MotorCommand"))


def test_out_of_range_target_clamped_and_reported(drv):
    drv.host("ARM", 250.0)
    frames = run_cycles(drv, 10, target=250.0)
    assert drv.fw.counters.clamped_commands > 0
    status = drv.decoded(frames, "FW_Status")
    assert status and status[-1]["Clamped"] == 1
    assert status[-1]["TargetSpeed"] == pytest.approx(drv.fw.config.max_speed_mm_s)


def test_ramp_limits_reference(drv):
    drv.host("ARM", 100.0)
    run_cycles(drv, 5, target=100.0)
    limit = drv.fw.config.accel_limit_mm_s2 * drv.period
    assert drv.fw.speed_ref_mm_s <= 5 * limit + 1e-9


def test_bad_crc_duplicate_and_late_frames_rejected(drv):
    msg = drv.host("ARM", 50.0)
    data = bytearray(msg.data)
    data[2] ^= 0x01
    drv.bus.inbox[-1] = can.Message(arbitration_id=msg.arbitration_id, data=data,
                                    is_extended_id=False)
    drv.cycle_frames()
    assert drv.fw.state is State.IDLE
    assert drv.fw.counters.rejected_decode == 1
    good = drv.host("ARM", 50.0)
    drv.bus.inbox.append(good)  # a duplicate of the same frame: same counter
    drv.cycle_frames()
    assert drv.fw.counters.rejected_counter == 1
    assert drv.fw.state is State.RUNNING
    old = drv.host("NONE", 50.0)
    drv.cycle_frames(160)
    for _ in range(3):
        drv.host("NONE", 50.0)
    drv.cycle_frames(160)
    drv.bus.inbox.append(old)  # an old frame, its counter 3 behind: late
    drv.cycle_frames(160)
    assert drv.fw.counters.rejected_counter == 2
    assert drv.fw.counters.rejected_stale == 0 and drv.fw.fault is Fault.NONE


def test_disarm_ramps_to_stop(drv):
    drv.host("ARM", 50.0)
    run_cycles(drv, 40)
    drv.host("DISARM", 50.0)
    drv.cycle_frames(160)
    assert drv.fw.state is State.STOPPING
    run_cycles(drv, 30, target=50.0)
    assert drv.fw.state is State.IDLE
    assert drv.fw.fault is Fault.NONE
