"""Operator requests against stale frames: the ARM token, DISARM as a level, CAN FD host
frames, and a forged SIM_Sync far ahead."""

from __future__ import annotations

import can

from firmware_model import Fault, State
from tests.fakes import Driver

STEP = 160


def arm_and_run(drv, cycles=30):
    arm = drv.host("ARM", 50.0)
    for k in range(cycles):
        if k % 2 == 0:
            drv.host("NONE", 50.0)
        drv.cycle_frames(STEP)
    assert drv.fw.state is State.RUNNING
    return arm


def test_heartbeat_offers_a_token_and_acknowledges(codec):
    drv = Driver(codec)
    frames = drv.cycle_frames()
    beat = drv.decoded(frames, "FW_Heartbeat")[0]
    assert beat["ArmToken"] == drv.fw.arm_token != 0
    assert beat["AckRequest"] == 0
    token = drv.fw.arm_token
    drv.host("ARM", 50.0)
    drv.cycle_frames()
    assert drv.fw.state is State.RUNNING and drv.fw.arm_token != token  # drawn anew
    frames = []
    for _ in range(5):
        frames += drv.cycle_frames()
    beat = drv.decoded(frames, "FW_Heartbeat")[-1]
    assert codec.choices("FW_Heartbeat", "AckRequest")[int(beat["AckRequest"])] == "ARM"


def test_arm_with_a_wrong_token_is_stale(codec):
    drv = Driver(codec)
    drv.cycle_frames()
    codes = {v: k for k, v in codec.choices("HOST_Command", "Request").items()}
    drv.bus.inbox.append(codec.message("HOST_Command", {
        "Request": codes["ARM"], "TargetSpeed": 50.0,
        "ArmToken": (drv.fw.arm_token % 255) + 1}, drv.host_e2e))
    drv.cycle_frames()
    assert drv.fw.state is State.FAULT and drv.fw.fault is Fault.STALE_DATA


def test_stored_arm_replayed_after_disarm_never_drives(codec):
    drv = Driver(codec)
    arm = arm_and_run(drv)
    for _ in range(30):  # the operator disarms: DISARM on every command
        drv.host("DISARM", 0.0)
        drv.cycle_frames(0)
    assert drv.fw.state is State.IDLE
    states = set()
    for _ in range(60):  # the stored ARM frame re-sent after every command
        drv.host("DISARM", 0.0)
        drv.bus.inbox.append(arm)
        frames = drv.cycle_frames(0)
        states.add(drv.fw.state)
        assert all(c["Mode"] == 0 for c in drv.decoded(frames, "FW_MotorCommand"))
    assert State.RUNNING not in states and State.ARMED not in states
    assert drv.fw.fault is Fault.STALE_DATA


def test_disarm_after_a_replayed_frame_is_not_lost(codec):
    drv = Driver(codec)
    arm_and_run(drv)
    sent = []
    for _ in range(16):
        sent.append(drv.host("NONE", 50.0))
        drv.cycle_frames(STEP)
    drv.bus.inbox.append(sent[-14])  # 14 frames old: its counter looks like the next
    drv.host("DISARM", 0.0)
    drv.cycle_frames(STEP)
    drv.host("DISARM", 0.0)  # the level, repeated
    drv.cycle_frames(STEP)
    assert drv.fw.state in (State.STOPPING, State.FAULT, State.IDLE)


def test_can_fd_host_frames_are_refused(codec):
    drv = Driver(codec)
    arm_and_run(drv)
    before = drv.fw.counters.rejected_decode
    for _ in range(10):
        msg = drv.host("NONE", 50.0)
        msg.is_fd = True
        drv.cycle_frames(STEP)
    assert drv.fw.counters.rejected_decode >= before + 10
    assert drv.fw.fault is Fault.HOST_TIMEOUT


def test_forged_sync_far_ahead_is_refused(codec):
    drv = Driver(codec)
    arm_and_run(drv)
    steps = drv.fw.steps
    drv.bus.inbox.append(codec.message("SIM_Sync", {"SimTime": 2_000_000 * drv.period,
                                                    "Cycle": 2_000_000}))
    drv.lockstep.poll()
    assert drv.fw.steps == steps and drv.lockstep.sync.rejected == 1
    for _ in range(5):
        drv.host("NONE", 50.0)
        drv.cycle_frames(STEP)
    assert drv.fw.steps == steps + 5 and drv.fw.state is State.RUNNING


def test_babbling_that_comes_and_goes_is_caught(codec):
    drv = Driver(codec)
    arm_and_run(drv)
    flood = can.Message(arbitration_id=0x000, data=bytes(8), is_extended_id=False)
    t0 = drv.fw.now
    for k in range(20):  # 3000 frames/s for 20 ms, then 20 ms of silence
        drv.host("NONE", 50.0)
        drv.cycle_frames(STEP, extra=[flood] * (60 if k % 2 == 0 else 0))
        if drv.fw.fault is not Fault.NONE:
            break
    assert drv.fw.fault is Fault.BABBLING and drv.fw.now - t0 <= 0.2


def test_forty_frames_a_period_is_babbling(codec):
    drv = Driver(codec)
    arm_and_run(drv)
    flood = can.Message(arbitration_id=0x000, data=bytes(8), is_extended_id=False)
    for _ in range(20):
        drv.host("NONE", 50.0)
        drv.cycle_frames(STEP, extra=[flood] * 38)
    assert drv.fw.fault is Fault.BABBLING
