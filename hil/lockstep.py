"""The single-process lockstep run: plant, host and firmware on one python-can channel.

Each cycle: the plant sends its sensor frames, the truth frames and SIM_Sync; the host
answers the SYNC when its command is due; the firmware handles everything received and
runs its control step on the SYNC, ending with its motor command; the plant records all
of it, takes the motor command for this cycle and integrates one period. Simulated time
only: the same seed gives the same frames, byte for byte.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dbc import Codec, load_codec
from firmware_model import Firmware
from hil.buses import DEFAULT_INTERFACE, fresh_virtual_channel, open_bus
from hil.estimation import EstimationCollector, estimation_metrics, estimator_config_for
from hil.nodes import HostNode, PlantNode
from hil.overrides import applied_overrides, apply_network_overrides
from hil.recorder import Recorder, open_log
from hil.report import ReportCollector, section_rows
from hil.wiring import control_period_s, firmware_config_from
from inpipe.errors import ConfigError
from sim_plant import DIFFERENTIALS, PAPER_ROBOT, Plant, RobotParams, load_network
from sim_plant.network import Network


@dataclass(frozen=True)
class Scenario:
    """Everything that defines a run. Defaults are the paper's scenario."""

    network: str | Path = "paper"
    orientation_deg: float = 0.0
    differential: str = "three_output"
    seed: int = 1
    params: RobotParams = PAPER_ROBOT
    target_mm_s: float | None = None  # None: the paper's 120 rpm input (50.265 mm/s)
    #: Give up (outcome "timeout") after this many times the theoretical traverse time.
    time_limit_factor: float = 3.0
    #: Fit the odometer (idler) wheel and send its frame (``--no-odometer``: False).
    odometer: bool = True

    def validate(self) -> None:
        if self.differential not in DIFFERENTIALS:
            raise ConfigError(f"unknown differential {self.differential!r} "
                              f"(choose from {', '.join(DIFFERENTIALS)})")
        if not math.isfinite(self.orientation_deg):
            raise ConfigError(f"orientation must be a finite angle in degrees, "
                              f"got {self.orientation_deg}")

    @property
    def target(self) -> float:
        return self.params.nominal_track_speed_mm_s if self.target_mm_s is None \
            else self.target_mm_s


@dataclass
class RunResult:
    report: dict[str, Any]
    collector: ReportCollector
    network: Network
    firmware: Firmware
    extra: dict[str, Any] = field(default_factory=dict)


Progress = Callable[[float, float], None]  # (fraction of travel done, sim time)


def run_lockstep(
    scenario: Scenario,
    *,
    interface: str = DEFAULT_INTERFACE,
    channel: str | None = None,
    log_path: Path | None = None,
    codec: Codec | None = None,
    progress: Progress | None = None,
) -> RunResult:
    """Run ``scenario`` to its end in lockstep and return the report."""
    scenario.validate()
    codec = codec or load_codec()
    network = load_network(scenario.network)
    params = apply_network_overrides(scenario.params, network).validate()
    rng = np.random.default_rng(scenario.seed)
    plant = Plant(params, network, scenario.orientation_deg % 360.0, scenario.differential,
                  rng)
    period = control_period_s(codec)
    log = open_log(log_path) if log_path is not None else None
    collector = ReportCollector(codec)
    estimation = EstimationCollector(codec)
    recorder = Recorder([collector, estimation], log)
    if interface == "virtual" and channel is None:
        channel = fresh_virtual_channel()
    buses = [open_bus(interface, channel, receive_own_messages=False) for _ in range(3)]
    wall0 = time.perf_counter()
    try:
        plant_bus, host_bus, fw_bus = buses
        plant_node = PlantNode(plant, plant_bus, codec, period, recorder)
        plant_node.odometer = scenario.odometer
        host = HostNode(host_bus, codec, scenario.target)
        estimator = estimator_config_for(params, network, scenario.differential)
        firmware = Firmware(fw_bus, firmware_config_from(params, codec, estimator=estimator),
                            codec)
        travel = plant.end_mm - plant.start_mm
        theory_time = travel / scenario.target
        max_cycles = int(scenario.time_limit_factor * theory_time / period) + 100
        outcome = "timeout"
        next_progress = 0.1
        for _ in range(max_cycles):
            plant_node.send_cycle()
            host.poll()
            firmware.poll()
            plant_node.wait_command(timeout_s=0.0 if interface == "virtual" else 1.0)
            plant_node.integrate()
            if plant.finished:
                outcome = "completed"
                break
            done = (plant.state.position_mm - plant.start_mm) / travel
            if progress is not None and done >= next_progress:
                progress(done, plant.time_s)
                next_progress += 0.1
    finally:
        for bus in buses:
            bus.shutdown()
        recorder.close()
    wall = time.perf_counter() - wall0
    start = host.first_command_s or 0.0
    traverse = plant.time_s - start
    sim_time = plant.time_s
    report: dict[str, Any] = {
        "scenario": network.name,
        "network_file": str(network.source) if network.source else None,
        "orientation_deg": scenario.orientation_deg,
        "differential": scenario.differential,
        "seed": scenario.seed,
        "outcome": outcome,
        "target_speed_mm_s": round(scenario.target, 4),
        "traverse_time_s": round(traverse, 3),
        "theory_traverse_time_s": round(theory_time, 3),
        "traverse_time_error_percent": round((traverse - theory_time) / theory_time * 100.0, 3),
        "travel_mm": round(travel, 2),
        "final_position_mm": round(plant.state.position_mm, 2),
        "sections": section_rows(collector, network, params, scenario.orientation_deg,
                                 scenario.target),
        "bus": {
            "frames": collector.frames,
            "frames_per_s": round(collector.frames / sim_time, 2) if sim_time else 0.0,
            "load_percent_500k": round(collector.bits / sim_time / 500_000 * 100.0, 3)
            if sim_time else 0.0,
            "by_message": dict(sorted(collector.by_name.items())),
        },
        "firmware": {
            "final_state": firmware.state.value,
            "fault": firmware.fault.value,
            "rejected_frames": firmware.counters.rejected,
        },
        "robot_overrides": applied_overrides(params, network),
        "estimation": estimation_metrics(estimation, params, scenario.target),
        "sim_time_s": round(sim_time, 3),
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(sim_time / wall, 2) if wall > 0 else None,
    }
    return RunResult(report, collector, network, firmware)
