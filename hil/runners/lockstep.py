"""The single-process lockstep run: plant, host and firmware on one python-can channel.

Each cycle: the plant sends its sensor frames, the truth frames and SIM_Sync; the host
answers the SYNC when its command is due; the firmware handles everything received and
runs its control step on the SYNC, ending with its motor command; the plant records all
of it, takes the motor command for this cycle and integrates one period. Simulated time
only: the same seed gives the same frames, byte for byte.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can
import numpy as np

from dbc import Codec
from firmware_model import Firmware
from firmware_model.firmware import State
from hil.analysis.report import build_report
from hil.buses import DEFAULT_INTERFACE, fresh_virtual_channel, open_node_bus
from hil.faults.injector import FaultInjector, FaultyBus
from hil.faults.plan import FaultPlan
from hil.mission import mission_of, mission_report
from hil.nodes import HostNode, PlantNode
from hil.runners.drivers import LockstepDriver
from hil.runners.safestop import CycleEnd, FaultWatch, safety_figures
from hil.scenario import (
    Progress,
    RunResult,
    RunSetup,
    Scenario,
    make_firmware,
    make_host,
    make_plant_node,
    prepare_run,
)
from inpipe.errors import WaitTimeoutError


def run_lockstep(
    scenario: Scenario,
    *,
    interface: str = DEFAULT_INTERFACE,
    channel: str | None = None,
    log_path: Path | None = None,
    codec: Codec | None = None,
    progress: Progress | None = None,
    bitrate: int | None = None,
    keep_series: bool = False,
    stop: Callable[[], bool] | None = None,
) -> RunResult:
    """Run ``scenario`` to its end in lockstep and return the report (``bitrate`` goes
    to the interfaces that set one; ``keep_series``: the collectors keep every cycle,
    for a plot). ``stop()`` true before a cycle ends the run there with outcome
    ``interrupted`` (hil.runners.interrupt). The log replaces ``log_path`` only when
    the run ends (or is interrupted); a run that raises leaves an existing file there
    as it was."""
    setup = prepare_run(scenario, codec, log_path, keep_series=keep_series)
    with setup.recorder.recording():
        return _run_lockstep(scenario, setup, interface, channel, progress, bitrate, stop)


@dataclass
class _Nodes:
    """The three nodes of a single-process run, on their buses."""

    buses: list[can.BusABC]
    plant: PlantNode
    host: HostNode
    firmware: Firmware
    driver: LockstepDriver
    injector: FaultInjector | None


def _open_nodes(scenario: Scenario, setup: RunSetup, interface: str, channel: str | None,
                bitrate: int | None) -> _Nodes:
    codec = setup.codec
    if interface == "virtual" and channel is None:
        channel = fresh_virtual_channel()
    bitrate = codec.bitrate if bitrate is None else bitrate
    buses: list[can.BusABC] = [open_node_bus(node, codec, interface, channel, bitrate,
                                             receive_own_messages=False)
                               for node in ("PLANT", "HOST", "FW")]
    injector = None
    if scenario.faults is not None:  # own RNG stream: the plant's noise stays the same
        plant = setup.plant
        injector = FaultInjector(scenario.faults, np.random.default_rng([scenario.seed, 5]),
                                 codec, clock=lambda: plant.time_s)
        injector.track_receivers = interface == "virtual"
        buses = [FaultyBus(b, injector) for b in buses]
    try:
        plant_bus, host_bus, fw_bus = buses
        plant_node = make_plant_node(setup, scenario, plant_bus)
        host = make_host(setup, scenario, host_bus,
                         None if scenario.faults is None else scenario.faults.disarm_at_s)
        firmware = make_firmware(scenario, setup.params, setup.network, codec, fw_bus)
        if isinstance(fw_bus, FaultyBus) and isinstance(plant_bus, FaultyBus):
            firmware.on_accept, firmware.on_reject = fw_bus.accepted, fw_bus.rejected
            plant_node.on_accept, plant_node.on_reject = plant_bus.accepted, plant_bus.rejected
    except BaseException:
        for bus in buses:
            bus.shutdown()
        raise
    driver = LockstepDriver(firmware, fw_bus)
    if injector is not None:
        driver.stalled = injector.stalled
    return _Nodes(buses, plant_node, host, firmware, driver, injector)


def _cycles(nodes: _Nodes, setup: RunSetup, ends: CycleEnd, watch: FaultWatch,
            wait_s: float, faulted: bool, stop: Callable[[], bool] | None) -> str:
    """Run the cycles to the run's end; its outcome."""
    plant_node, host, firmware, injector = nodes.plant, nodes.host, nodes.firmware, \
        nodes.injector

    def safe_stopped(now: float) -> bool:
        return watch.update(firmware, now, host)

    missed = 0
    for _ in range(setup.limits.max_cycles):
        if stop is not None and stop():
            return "interrupted"
        plant_node.send_cycle()
        host.poll()
        if injector is not None:
            injector.driving = firmware.state in (State.RUNNING, State.STOPPING)
        nodes.driver.poll()
        try:
            plant_node.wait_command(timeout_s=wait_s)
            missed = 0
        except WaitTimeoutError:
            if not faulted:
                raise
            missed += 1  # the power stage holds the last command, then brakes
            if missed * setup.period > setup.params.power_stage_timeout_s:
                plant_node.trip()
        end = ends.close(plant_node, safe_stopped)
        if end is not None:
            return end
    return "timeout"


def _run_lockstep(scenario: Scenario, setup: RunSetup, interface: str, channel: str | None,
                  progress: Progress | None, bitrate: int | None,
                  stop: Callable[[], bool] | None) -> RunResult:
    nodes = _open_nodes(scenario, setup, interface, channel, bitrate)
    #: The safe-stop rule and the truth-side safety figures, in every run.
    watch = FaultWatch(scenario.faults or FaultPlan("none"))
    ends = CycleEnd(setup.plant, setup.limits.travel_mm, progress,
                    mission=mission_of(nodes.host))
    wall0 = time.perf_counter()
    try:
        outcome = _cycles(nodes, setup, ends, watch,
                          0.0 if interface == "virtual" else 1.0, scenario.faults is not None,
                          stop)
    finally:
        for bus in nodes.buses:
            bus.shutdown()
    setup.recorder.close()
    wall = time.perf_counter() - wall0
    firmware = nodes.firmware
    faults = None if nodes.injector is None else \
        watch.summary(nodes.injector, firmware, nodes.plant, ends)
    report = build_report(scenario, setup, outcome, nodes.host.first_command_s, firmware, wall,
                          safety=safety_figures(ends), faults=faults,
                          mission=mission_report(nodes.host))
    return RunResult(report, setup.collector, setup.network, firmware, setup.estimation)
