"""The firmware's own stall, the power stage's latched enable, stops without a trusted
measurement, the fault memory, DBC ranges and a second sender (docs/stalls.md)."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from dbc import E2EState
from firmware_model import Fault, State
from firmware_model.safety import SenderCheck
from hil.analysis.recorder import Recorder
from hil.faults.plan import builtin_plan
from hil.nodes import PlantNode
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
from sim_plant import PAPER_ROBOT, Plant, load_network
from tests.fakes import STEP, Driver, ListBus, running
from tests.helpers import SHORT, NullSink


def last_command(d: Driver) -> dict[str, float]:
    return d.decoded(d.bus.sent, "FW_MotorCommand")[-1]


def test_steps_a_power_stage_timeout_apart_are_the_firmwares_own_overrun(codec):
    d = running(codec)
    fw = d.fw
    gap = fw.config.max_step_gap_s
    assert gap == pytest.approx(fw.config.power_stage_timeout_s - fw.config.control_period_s)
    fw.step(fw.now + gap)  # exactly the bound: no stall (the host is silent that long)
    assert fw.fault is Fault.HOST_TIMEOUT and fw.stalls == 0
    d = running(codec)
    fw = d.fw
    fw.step(fw.now + 0.3)  # stopped 0.3 s (SIGSTOP, a debugger, a swapped page)
    assert fw.fault is Fault.OVERRUN and fw.state is State.FAULT
    assert last_command(d)["Mode"] == 0 and fw.duty == 0.0
    assert fw.stalls == 1 and fw.worst_step_gap_s == pytest.approx(0.3)
    # the host's silence over the stall is the stall's effect: OVERRUN stays the cause
    fw.step(fw.now + 0.02)
    assert fw.fault is Fault.OVERRUN
    assert fw.first_fault is Fault.OVERRUN and fw.fault_memory[Fault.OVERRUN].latched


def test_a_frame_while_the_step_is_overdue_is_judged_after_the_overrun(codec):
    """The control task starved while frames still come (an ISR runs): the brake the
    power stage applied meanwhile shows in the encoders; the firmware blames itself."""
    d = running(codec)
    fw = d.fw
    msg = codec.message("PLANT_MotorEncoder", {"ShaftCount": d.shaft, "MotorCurrent": 0.5,
                                               "SupplyVoltage": 24.0}, d.plant_e2e)
    fw.handle(msg, fw.now + 0.2)
    assert fw.fault is Fault.OVERRUN and fw.state is State.FAULT


def test_a_stall_while_idle_is_counted_not_latched(codec):
    d = Driver(codec)
    d.cycle_frames()
    d.fw.step(d.fw.now + 1.0)
    assert d.fw.state is State.IDLE and d.fw.fault is Fault.NONE and d.fw.stalls == 1


def test_a_latched_fault_keeps_its_first_cause(codec):
    d = running(codec)
    fw = d.fw
    fw.latch_fault(Fault.STALE_DATA)
    fw.latch_fault(Fault.SLIDING)
    fw.latch_fault(Fault.SLIDING)
    fw.latch_fault(Fault.HOST_TIMEOUT)
    assert fw.fault is Fault.STALE_DATA
    assert [(r.fault, r.count, r.latched) for r in fw.fault_memory.values()] == [
        (Fault.STALE_DATA, 1, True), (Fault.SLIDING, 2, False), (Fault.HOST_TIMEOUT, 1, False)]


def test_a_stop_without_a_fresh_shaft_sample_brakes_open_loop(codec):
    """A controlled stop (host lost) controls speed only on a measurement it has: with
    the shaft encoder gone too, it brakes instead of driving on the last sample."""
    d = running(codec)
    d.fw.latch_fault(Fault.HOST_TIMEOUT)
    assert d.fw.state is State.STOPPING
    d.cycle_frames(STEP)
    assert last_command(d)["Mode"] == 1  # ramping down under speed control
    for _ in range(4):  # the shaft encoder's frames stop
        d.cycle_frames(STEP, sensors=False)
    assert d.fw.state is State.FAULT and last_command(d)["Mode"] == 0
    assert d.fw.fault is Fault.HOST_TIMEOUT


@pytest.mark.parametrize("request_code", [4, 9, 15])
def test_a_value_outside_its_dbc_choices_is_rejected_and_counted(codec, request_code):
    """HOST_Command.Request has 4 bits on the wire and the choices 0-3: 4-15 with a valid
    CRC and counter are refused, never acted on (no feed of the host watchdog)."""
    d = running(codec)
    before = d.fw.last_host_command_s
    message = codec.db.get_message_by_name("HOST_Command")
    raw = {"CRC": 0, "AliveCounter": 0, "Request": request_code, "TargetSpeed": 5000,
           "ArmToken": 0}
    forged = can.Message(arbitration_id=message.frame_id, is_extended_id=False,
                         data=message.encode(raw, scaling=False, strict=False))
    counter = d.host_e2e.next_counter("HOST_Command")
    d.bus.inbox.append(can.Message(arbitration_id=message.frame_id, is_extended_id=False,
                                   data=codec.with_counter(forged, counter)))
    d.cycle_frames(STEP)
    assert d.fw.counters.rejected_range == 1
    assert d.fw.last_host_command_s == before
    assert d.fw.fault is Fault.NONE


def test_codec_names_what_is_out_of_range(codec):
    from dbc.codec import Decoded

    assert codec.out_of_range(Decoded("HOST_Command", {"CRC": 0, "AliveCounter": 0,
                                                       "Request": 2, "TargetSpeed": 300.0,
                                                       "ArmToken": 7}, 0)) is None
    why = codec.out_of_range(Decoded("HOST_Command", {"CRC": 0, "AliveCounter": 0,
                                                      "Request": 2, "TargetSpeed": 327.67,
                                                      "ArmToken": 7}, 0))
    assert why is not None and "TargetSpeed" in why


def test_sender_check_rate_and_interleaved_counters():
    check = SenderCheck()
    # one sender, every 40 ms, a few late frames (reordering): never two senders
    assert all(check.on_frame("HOST_Command", 0.04 * k, 0.04, behind=k % 7 == 0) is None
               for k in range(500))
    # a second sender at the same rate, 2 ms behind: caught within its first frames
    check = SenderCheck()
    found = None
    for k in range(100):
        check.on_frame("HOST_Command", 0.04 * k, 0.04, behind=False)
        found = check.on_frame("HOST_Command", 0.04 * k + 0.002, 0.04, behind=True)
        if found is not None:
            break
    assert found is not None and k < 10


def test_the_power_stage_stays_braked_after_its_watchdog_until_a_brake_command(codec):
    plant = Plant(PAPER_ROBOT, load_network(SHORT), 0.0, "three_output",
                  np.random.default_rng(0))
    node = PlantNode(plant, ListBus(), codec, 0.02, Recorder([NullSink()]))  # type: ignore[arg-type]
    node.sync = False
    e2e = E2EState()

    def command(mode: int, now: float) -> bool:
        msg = codec.message("FW_MotorCommand", {"Mode": mode, "Duty": 40.0, "SyncCycle": 0},
                            e2e)
        return node.take_command(msg, now)

    assert command(1, 0.0) and not node.drive.brake
    node.trip()
    assert node.drive.brake and node.tripped and node.trips == 1
    assert command(1, 0.02) and node.drive.brake  # DRIVE out of the brake: refused
    assert node.drive_refused == 1
    assert command(0, 0.04) and node.drive.brake and not node.tripped  # BRAKE re-enables
    assert command(1, 0.06) and not node.drive.brake


@pytest.mark.slow
@pytest.mark.parametrize("plan, fault", [("stall-firmware", Fault.OVERRUN),
                                         ("stall-firmware-2s", Fault.OVERRUN),
                                         ("second-host", Fault.SECOND_SENDER)])
def test_lockstep_stall_and_second_host_plans(codec, plan, fault):
    """In lockstep a stalled firmware (its control task skips 0.3 s or 2 s of steps)
    and a second host (each command again, 2 ms later, a counter behind) latch their own
    fault, brake, and never drive out of the power stage's brake."""
    scenario = Scenario(network=SHORT, faults=builtin_plan(plan, codec), seed=1)
    result = run_lockstep(scenario, codec=codec)
    report = result.report
    f = report.faults
    assert f is not None and report.outcome == "safe_stop"
    assert f.fault_at_stop == fault.value and f.final_fault == fault.value
    assert f.drive_after_brake == 0 and not f.drove_without_arm
    assert f.time_to_safe_state_s is not None and f.time_to_safe_state_s <= 0.2
    assert f.max_true_speed_mm_s <= result.firmware.config.max_speed_mm_s
    assert math.isfinite(f.max_reverse_mm)


def test_a_shaft_count_jump_brakes_open_loop_instead_of_a_speed_controlled_stop(codec):
    """One shaft frame with its count 30000 ahead (valid CRC and counter) latches
    STALE_DATA; the measurement is then not to be believed, so no speed-controlled
    ramp-down winds up on it: the brake at once, and it stays braked."""
    d = running(codec)
    d.shaft += 30000
    d.cycle_frames(STEP)
    d.shaft -= 30000
    assert d.fw.fault is Fault.STALE_DATA and d.fw.state is State.FAULT
    for _ in range(10):
        d.cycle_frames(STEP)
        assert last_command(d)["Mode"] == 0 and d.fw.duty == 0.0


def test_a_host_that_sees_another_hosts_command_disarms_then_stops(codec):
    from hil.nodes import HostNode

    bus = ListBus()
    host = HostNode(bus, codec, 50.0)  # type: ignore[arg-type]
    host.on_time(0.0)
    assert host.conflict is None and len(bus.sent) == 1
    other = codec.message("HOST_Command", {"Request": 0, "TargetSpeed": 80.0, "ArmToken": 0},
                          E2EState())
    host.handle(other)
    assert host.conflict is not None and "another host" in host.conflict
    t = 0.0
    while not host.done and t < 5.0:
        t += host.period_s
        host.on_time(t)
    assert host.done and t == pytest.approx(host.CONFLICT_DISARM_S + host.period_s, abs=0.05)
    commands = [d for d in (codec.decode(m) for m in bus.sent[1:])]
    disarm = {v: k for k, v in codec.choices("HOST_Command", "Request").items()}["DISARM"]
    assert commands and all(int(c.signals["Request"]) == disarm and
                            c.signals["TargetSpeed"] == 0.0 for c in commands)
    sent = len(bus.sent)
    host.on_time(t + 1.0)
    assert len(bus.sent) == sent  # stopped: nothing more
