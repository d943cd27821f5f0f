"""Fuzz: every receive path of the nodes (firmware, plant node, host node, report
collector) with arbitrary IDs, DLCs and payloads, mixed into normal traffic."""

from __future__ import annotations

import contextlib
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from firmware_model import State
from hil.nodes import HostNode, PlantNode
from hil.recorder import Recorder
from hil.report import ReportCollector
from inpipe.errors import WaitTimeoutError
from sim_plant import PAPER_ROBOT, Plant, load_network
from tests.conftest import DATA
from tests.fakes import Driver, ListBus
from tests.fuzzing import frame_lists

pytestmark = pytest.mark.fuzz

_NETWORK = load_network(DATA / "short.toml")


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
        sent = drv.cycle_frames(160)
        assert isinstance(drv.fw.state, State)
        assert abs(drv.fw.speed_ref_mm_s) <= cfg.max_speed_mm_s + 1e-9
        assert abs(drv.fw.duty) <= cfg.duty_limit + 1e-12
        assert math.isfinite(drv.fw.duty)
        for cmd in drv.decoded(sent, "FW_MotorCommand"):
            assert abs(cmd["Duty"]) <= cfg.duty_limit * 100.0 + 1e-9
            if drv.fw.state not in (State.RUNNING, State.STOPPING):
                assert cmd["Mode"] == 0
    for msg in junk:
        drv.lockstep.handle(msg)
    assert isinstance(drv.fw.state, State)


class _NullSink:
    def on_message_received(self, msg):
        pass


@given(frame_lists)
def test_plant_node_receive_never_raises(codec, junk):
    plant = Plant(PAPER_ROBOT, _NETWORK, 0.0, "three_output", np.random.default_rng(0))
    bus = ListBus()
    node = PlantNode(plant, bus, codec, 0.02, Recorder([_NullSink()]))  # type: ignore[arg-type]
    for k in range(0, len(junk) + 1, 8):
        bus.inbox.extend(junk[k:k + 8])
        with contextlib.suppress(WaitTimeoutError):
            node.wait_command(timeout_s=0.0)
        assert node.drive.brake or abs(node.drive.duty) <= 1.0
        node.cycle += 1


@given(frame_lists)
def test_host_node_receive_never_raises(codec, junk):
    bus = ListBus()
    host = HostNode(bus, codec, 50.0)  # type: ignore[arg-type]
    for msg in junk:
        host.handle(msg)
    for msg in bus.sent:
        d = codec.decode(msg)
        assert d.name == "HOST_Command" and d.signals["TargetSpeed"] == pytest.approx(50.0)


@given(frame_lists)
def test_report_collector_never_raises(codec, junk):
    collector = ReportCollector(codec)
    for msg in junk:
        collector.on_message_received(msg)
    assert collector.frames == len(junk)
