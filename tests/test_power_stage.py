"""The plant node's power stage: it drives only on a fresh FW_MotorCommand with Mode =
DRIVE; any mode it does not know brakes, and stale commands are refused."""

from __future__ import annotations

import numpy as np
import pytest

from dbc import E2EState
from hil.analysis.recorder import Recorder
from hil.nodes import PlantNode
from inpipe.errors import WaitTimeoutError
from sim_plant import PAPER_ROBOT, Plant, load_network
from tests.fakes import ListBus
from tests.helpers import NullSink


@pytest.fixture
def node(codec):
    plant = Plant(PAPER_ROBOT, load_network("paper"), 0.0, "three_output",
                  np.random.default_rng(0))
    return PlantNode(plant, ListBus(), codec, 0.02,  # type: ignore[arg-type]
                     Recorder([NullSink()]))


def command(codec, e2e, node, mode, duty=40.0):
    """A motor command with any 4-bit Mode (the encoder saturates at the DBC's range, so
    the nibble is set by hand and the CRC recomputed, as a faulty sender would)."""
    msg = codec.message("FW_MotorCommand", {"Mode": 1, "Duty": duty,
                                            "SyncCycle": node.cycle}, e2e)
    data = bytearray(msg.data)
    data[1] = (data[1] & 0x0F) | (mode << 4)
    msg.data = bytearray(data)
    msg.data = bytearray(codec.with_counter(msg, data[1] & 0x0F))
    assert codec.decode(msg).signals["Mode"] == mode
    return msg


@pytest.mark.parametrize(("mode", "brake"), [(1, False), (0, True), (2, True), (7, True),
                                             (15, True)])
def test_only_drive_drives(codec, node, mode, brake):
    e2e = E2EState()
    node.bus.inbox.append(command(codec, e2e, node, mode))
    node.wait_command(timeout_s=0.0)
    assert node.drive.brake is brake
    assert node.unknown_modes == (1 if mode > 1 else 0)


def test_stale_command_is_refused(codec, node):
    e2e = E2EState()
    old = command(codec, e2e, node, 0)
    node.bus.inbox.append(old)
    node.wait_command(timeout_s=0.0)
    node.cycle += 1
    for _ in range(13):
        e2e.next_counter("FW_MotorCommand")
    node.bus.inbox.append(command(codec, e2e, node, 1))  # counter 14 ahead: stale
    node.bus.inbox.append(command(codec, E2EState(), node, 1))  # counter 0: a duplicate
    with pytest.raises(WaitTimeoutError, match="no FW_MotorCommand"):
        node.wait_command(timeout_s=0.0)
    assert node.drive.brake and node.rejected == 2
