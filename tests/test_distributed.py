"""The three nodes as separate serving loops (threads here, processes on SocketCAN):
the same log and report as the single-process run, and dead nodes end the run."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import can
import pytest

from dbc import load_codec
from firmware_model.firmware import Fault
from hil.buses import fresh_virtual_channel, open_bus
from hil.cli import build_parser
from hil.cli.options import scenario_from_args
from hil.nodes import HostNode
from hil.runners.lockstep import run_lockstep
from hil.runners.processes import (
    PlantTimeouts,
    ServeTimeouts,
    run_plant,
    serve_firmware,
    serve_host,
)
from hil.scenario import Scenario, make_firmware, prepare_run
from tests.helpers import TINY

WALL = {"wall_time_s", "real_time_factor"}


def _quiet(_: str) -> None:
    pass


def _start_nodes(scenario: Scenario, channel: str, host: bool = True
                 ) -> tuple[list[threading.Thread], dict[str, Any], list[can.BusABC]]:
    setup = prepare_run(scenario, None, None)
    out: dict[str, Any] = {}
    timeouts = ServeTimeouts(start_s=30.0, idle_s=2.0)
    fw_bus = open_bus("virtual", channel)
    firmware = make_firmware(scenario, setup.params, setup.network, setup.codec, fw_bus)
    out["firmware"] = firmware
    buses = [fw_bus]
    threads = [threading.Thread(target=lambda: out.setdefault(
        "fw_rc", serve_firmware(firmware, fw_bus, timeouts=timeouts, say=_quiet)))]
    if host:
        host_bus = open_bus("virtual", channel)
        node = HostNode(host_bus, load_codec(), scenario.target)
        buses.append(host_bus)
        threads.append(threading.Thread(target=lambda: out.setdefault(
            "host_rc", serve_host(node, host_bus, timeouts=timeouts, say=_quiet))))
    for t in threads:
        t.start()
    return threads, out, buses


def _finish(threads: list[threading.Thread], buses: list[can.BusABC]) -> None:
    for t in threads:
        t.join(timeout=60.0)
        assert not t.is_alive()
    for bus in buses:
        bus.shutdown()


@pytest.mark.slow
@pytest.mark.parametrize("odometer", [True, False], ids=["odometer", "no-odometer"])
def test_threads_match_single_process(tmp_path: Path, odometer: bool) -> None:
    """On the tiny network: the wiring is under test, not the pipe."""
    scenario = Scenario(network=TINY, seed=4, odometer=odometer)
    single_log = tmp_path / "single.log"
    single_report = run_lockstep(scenario, log_path=single_log).report.to_json()
    channel = fresh_virtual_channel()
    threads, out, buses = _start_nodes(scenario, channel)
    plant_bus = open_bus("virtual", channel)
    try:
        report = run_plant(scenario, plant_bus, log_path=tmp_path / "multi.log",
                           timeouts=PlantTimeouts(10.0, 10.0), say=_quiet).to_json()
    finally:
        plant_bus.shutdown()
        _finish(threads, buses)
    assert (tmp_path / "multi.log").read_bytes() == single_log.read_bytes()
    assert {k: v for k, v in report.items() if k not in WALL} == \
        {k: v for k, v in single_report.items() if k not in WALL}
    assert out["fw_rc"] == 0 and out["host_rc"] == 0
    assert out["firmware"].fault is Fault.SYNC_TIMEOUT  # SYNC stopped while running
    assert report["estimation"]["odometer_wheel"] is odometer


def test_plant_command_no_odometer_option() -> None:
    args = build_parser().parse_args(["plant", "--no-odometer", "--seed", "3"])
    assert scenario_from_args(args).odometer is False
    assert scenario_from_args(build_parser().parse_args(["plant"])).odometer is True


def _host_dying_after(host: HostNode, bus: can.BusABC, syncs: int) -> None:
    sync_id = host.codec.info("SIM_Sync").frame_id
    while syncs > 0:
        msg = bus.recv(timeout=5.0)
        assert msg is not None
        host.handle(msg)
        syncs -= msg.arbitration_id == sync_id


def test_dead_host_safe_stop(short_network: Path) -> None:
    scenario = Scenario(network=short_network, seed=4)
    channel = fresh_virtual_channel()
    threads, out, buses = _start_nodes(scenario, channel, host=False)
    host_bus = open_bus("virtual", channel)
    buses.append(host_bus)
    host = HostNode(host_bus, load_codec(), scenario.target)
    threads.append(threading.Thread(target=_host_dying_after, args=(host, host_bus, 50)))
    threads[-1].start()
    plant_bus = open_bus("virtual", channel)
    said: list[str] = []
    try:
        report = run_plant(scenario, plant_bus, timeouts=PlantTimeouts(10.0, 1.0),
                           say=said.append).to_json()
    finally:
        plant_bus.shutdown()
        _finish(threads, buses)
    assert report["outcome"] == "safe_stop"
    assert report["firmware"] == {"final_state": "FAULT", "fault": "HOST_TIMEOUT",
                                  "rejected_frames": 0}
    assert any("no HOST_Command for cycle 50" in line for line in said)
    assert out["fw_rc"] == 4  # a fault other than SYNC_TIMEOUT was latched


def test_dead_firmware_fails_the_run(short_network: Path) -> None:
    channel = fresh_virtual_channel()
    plant_bus = open_bus("virtual", channel)
    try:
        report = run_plant(Scenario(network=short_network), plant_bus,
                           timeouts=PlantTimeouts(0.2, 0.2), say=_quiet).to_json()
    finally:
        plant_bus.shutdown()
    assert report["outcome"] == "failed"
    assert "no FW_MotorCommand for cycle 0" in report["error"]
