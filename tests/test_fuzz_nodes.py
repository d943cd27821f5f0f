"""Fuzz: every receive path of the nodes (firmware, plant node, host node, report
collector) with arbitrary IDs, DLCs and payloads, mixed into normal traffic."""

from __future__ import annotations

import contextlib
import functools
import math

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import load_codec
from firmware_model import Fault, State
from hil.analysis.recorder import Recorder
from hil.analysis.series import ReportCollector
from hil.nodes import HostNode, PlantNode
from inpipe.errors import FrameError, WaitTimeoutError
from sim_plant import PAPER_ROBOT, Plant, load_network
from tests.fakes import Driver, ListBus
from tests.fuzzing import corrupted_frames, frame_lists
from tests.helpers import SHORT, NullSink

pytestmark = pytest.mark.fuzz

_NETWORK = load_network(SHORT)


@given(frame_lists, st.lists(st.integers(0, 3), min_size=1, max_size=30))
def test_firmware_never_raises_never_overspeeds(codec, junk, schedule):
    drv = Driver(codec)
    cfg = drv.fw.config
    junk = list(junk)
    for k, what in enumerate(schedule):
        if what == 1:
            drv.host("ARM" if k == 0 else "NONE", 80.0)
        elif what == 2:
            drv.host("NONE", 1e4)  # beyond the limit: clamped
        for _ in range(min(len(junk), 3)):
            drv.bus.inbox.append(junk.pop())
        ref_before, fault_before = drv.fw.speed_ref_mm_s, drv.fw.fault
        sent = drv.cycle_frames(160)
        assert abs(drv.fw.speed_ref_mm_s) <= cfg.max_speed_mm_s + 1e-9
        assert abs(drv.fw.duty) <= cfg.duty_limit + 1e-12
        assert math.isfinite(drv.fw.duty)
        # the reference moves within its ramp, but to zero on a brake (FAULT)
        ramp = max(cfg.accel_limit_mm_s2, cfg.stop_decel_mm_s2) * cfg.control_period_s
        moved = abs(drv.fw.speed_ref_mm_s - ref_before)
        assert moved <= ramp + 1e-9 or (drv.fw.speed_ref_mm_s == 0.0 and
                                        drv.fw.state in (State.FAULT, State.IDLE)), moved
        # a latched fault keeps its first cause (only a CLEAR, to NONE, ends it)
        assert fault_before is Fault.NONE or drv.fw.fault in (fault_before, Fault.NONE)
        for cmd in drv.decoded(sent, "FW_MotorCommand"):
            assert abs(cmd["Duty"]) <= cfg.duty_limit * 100.0 + 1e-9
            if drv.fw.state not in (State.RUNNING, State.STOPPING):
                assert cmd["Mode"] == 0
    counters = drv.fw.counters
    for msg in junk:  # the rest alone: every frame counted, the undecodable rejected
        received, rejected = counters.received, counters.rejected_decode
        try:
            codec.decode(msg)
            undecodable = False
        except FrameError:
            undecodable = True
        drv.lockstep.handle(msg)
        assert counters.received == received + 1
        if undecodable:
            assert counters.rejected_decode == rejected + 1
        else:  # only a SIM_Sync its check refused counts here
            assert counters.rejected_decode <= rejected + 1


@given(st.lists(corrupted_frames(), min_size=1, max_size=12))
def test_corrupted_frames_are_counted_and_change_nothing(codec, bad):
    """Frames of ours with one byte changed, mixed into an idle firmware's traffic: each
    one raises the rejected-frame count that FW_Status reports, and none is obeyed."""
    drv = Driver(codec)
    drv.cycle_frames()
    for k in range(0, len(bad), 3):
        drv.host("NONE", 50.0)
        drv.cycle_frames(extra=bad[k:k + 3])
    frames = []
    for _ in range(5):  # FW_Status goes out every 100 ms
        drv.host("NONE", 50.0)
        frames += drv.cycle_frames()
    assert drv.fw.counters.rejected_decode == len(bad)
    assert drv.fw.counters.rejected == len(bad)
    assert drv.decoded(frames, "FW_Status")[-1]["RejectedFrames"] == len(bad)
    assert drv.fw.state is State.IDLE and not drv.fw.fault_latched


@given(frame_lists)
def test_plant_node_receive_never_raises(codec, junk):
    plant = Plant(PAPER_ROBOT, _NETWORK, 0.0, "three_output", np.random.default_rng(0))
    bus = ListBus()
    node = PlantNode(plant, bus, codec, 0.02, Recorder([NullSink()]))  # type: ignore[arg-type]
    for k in range(0, len(junk) + 1, 8):
        bus.inbox.extend(junk[k:k + 8])
        with contextlib.suppress(WaitTimeoutError):
            node.wait_command(timeout_s=0.0)
        assert node.drive.brake or abs(node.drive.duty) <= 1.0
        node.cycle += 1


@given(frame_lists)
def test_host_node_receive_never_raises(codec, junk):
    """The host commands its target; once it has seen another host's intact command,
    only DISARM with target 0."""
    bus = ListBus()
    host = HostNode(bus, codec, 50.0)  # type: ignore[arg-type]
    before_conflict = None
    for msg in junk:
        host.handle(msg)
        if host.conflict is not None and before_conflict is None:
            before_conflict = len(bus.sent)
    disarm = {v: k for k, v in codec.choices("HOST_Command", "Request").items()}["DISARM"]
    for k, msg in enumerate(bus.sent):
        d = codec.decode(msg)
        assert d.name == "HOST_Command"
        if before_conflict is None or k < before_conflict:
            assert d.signals["TargetSpeed"] == pytest.approx(50.0)
        else:
            assert d.signals["TargetSpeed"] == 0.0 and d.signals["Request"] == disarm


@given(frame_lists)
def test_report_collector_never_raises(codec, junk):
    collector = ReportCollector(codec)
    for msg in junk:
        collector.on_message_received(msg)
    assert collector.frames == len(junk)


def _drive(codec, replays: dict[int, list[int]], cycles: int = 70):
    """The fake robot armed and driven for ``cycles``; at cycle k the sensor and host
    frames sent ``age`` cycles before are replayed for every age in ``replays[k]``.
    Returns the duty of every cycle and the cycle a fault latched (None: never)."""
    drv = Driver(codec)
    drv.tracks = True
    sent: list[list[can.Message]] = []
    duties, faulted = [], None
    for k in range(cycles):
        host = [drv.host("ARM" if k == 0 else "NONE", 50.0)] if k % 2 == 0 else []
        extra = [m for age in replays.get(k, []) if age <= len(sent) for m in sent[-age]]
        before = len(drv.history)
        drv.cycle_frames(160, extra=extra)
        sent.append(host + drv.history[before:])
        duties.append(drv.fw.duty)
        if faulted is None and drv.fw.fault_latched:
            faulted = k
    return duties, faulted, drv


@functools.cache
def _clean_duties() -> tuple[float, ...]:
    duties, fault, _ = _drive(load_codec(), {})
    assert fault is None
    return tuple(duties)


#: Each example drives 70 cycles: a twentieth of the profile's examples (500 in the fuzz
#: job), at least 25.
@settings(max_examples=max(25, settings().max_examples // 20))
@given(st.dictionaries(st.integers(1, 69), st.lists(st.integers(1, 40), min_size=1,
                                                    max_size=3), max_size=6))
def test_replayed_frames_never_steer_the_firmware(codec, replays):
    """Old genuine frames (any age, any cycle) mixed into a drive: until a fault latches
    the firmware commands what it would have without them (within a small margin: at a
    near standstill an old encoder sample is physically plausible); once one latches it
    never drives again."""
    clean = _clean_duties()
    dirty, faulted, drv = _drive(codec, replays)
    end = len(clean) if faulted is None else faulted
    for k in range(end):
        assert abs(dirty[k] - clean[k]) <= 0.15, (k, dirty[k], clean[k])
    if faulted is not None:
        assert drv.fw.state is State.FAULT or drv.fw.state is State.STOPPING
        assert all(abs(d) <= drv.fw.config.duty_limit + 1e-12 for d in dirty)
