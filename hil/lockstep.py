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
from hil.faults import FaultInjector, FaultPlan, FaultyBus
from hil.nodes import HostNode, PlantNode
from hil.overrides import applied_overrides, apply_network_overrides
from hil.recorder import Recorder, open_log
from hil.report import ReportCollector, section_rows
from hil.wiring import control_period_s, firmware_config_from
from inpipe.errors import ConfigError, WaitTimeoutError
from sim_plant import DIFFERENTIALS, PAPER_ROBOT, DriveInput, Plant, RobotParams, load_network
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
    #: Faults injected into every node's transmissions (hil.faults); None: a clean bus.
    faults: FaultPlan | None = None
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
    injector = None
    if scenario.faults is not None:  # own RNG stream: the plant's noise stays the same
        injector = FaultInjector(scenario.faults, np.random.default_rng([scenario.seed, 5]),
                                 codec, clock=lambda: plant.time_s)
        buses = [FaultyBus(b, injector) for b in buses]
    faults = _FaultWatch(scenario.faults) if scenario.faults is not None else None
    wall0 = time.perf_counter()
    try:
        plant_bus, host_bus, fw_bus = buses
        plant_node = PlantNode(plant, plant_bus, codec, period, recorder)
        plant_node.odometer = scenario.odometer
        host = HostNode(host_bus, codec, scenario.target)
        estimator = estimator_config_for(params, network, scenario.differential)
        firmware = Firmware(fw_bus, firmware_config_from(params, codec, estimator=estimator),
                            codec)
        if injector is not None:
            firmware.on_accept = plant_node.on_accept = injector.accept_hook
        travel = plant.end_mm - plant.start_mm
        theory_time = travel / scenario.target
        max_cycles = int(scenario.time_limit_factor * theory_time / period) + 100
        outcome = "timeout"
        next_progress = 0.1
        missed = 0
        for _ in range(max_cycles):
            plant_node.send_cycle()
            host.poll()
            firmware.poll()
            try:
                plant_node.wait_command(timeout_s=0.0 if interface == "virtual" else 1.0)
                missed = 0
            except WaitTimeoutError:
                if faults is None:
                    raise
                missed += 1  # the power stage holds the last command, then brakes
                if missed * period > firmware.config.host_timeout_s:
                    plant_node.drive = DriveInput(brake=True)
            plant_node.integrate()
            if plant.finished:
                outcome = "completed"
                break
            if faults is not None and faults.update(firmware, plant.time_s):
                outcome = "safe_stop"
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
    extra: dict[str, Any] = {}
    if faults is not None and injector is not None:
        extra = faults.summary(injector, firmware, plant_node)
        report["faults"] = extra
    return RunResult(report, collector, network, firmware, extra)


class _FaultWatch:
    """Follows the firmware's state during a faulted run (simulated time only)."""

    #: A run ends as a safe stop once the firmware has been in FAULT this long.
    SETTLE_S = 2.0

    def __init__(self, plan: FaultPlan) -> None:
        self.plan = plan
        self.was_running = False
        self.left_running_s: float | None = None
        self.last_host_s: float | None = None
        self.fault_since: float | None = None
        self.fault: str = "NONE"
        self._host_before = -math.inf  # last host command accepted before this step

    def update(self, firmware: Firmware, now: float) -> bool:
        state = firmware.state.value
        if state == "RUNNING":
            self.was_running = True
        elif self.was_running and self.left_running_s is None and \
                firmware.now >= self.plan.start_s:
            self.left_running_s = firmware.now
            self.last_host_s = self._host_before
            self.fault = firmware.fault.value
        self._host_before = firmware.last_host_command_s
        if state == "FAULT":
            self.fault_since = now if self.fault_since is None else self.fault_since
            return now - self.fault_since >= self.SETTLE_S
        self.fault_since = None
        return False

    def summary(self, injector: FaultInjector, firmware: Firmware,
                plant_node: PlantNode) -> dict[str, Any]:
        left = self.left_running_s
        return {
            "plan": self.plan.name,
            "stop_due": self.plan.stop_due,
            "fault_start_s": self.plan.start_s,
            "injected": injector.stats.total,
            "injected_by_kind": dict(sorted(injector.stats.injected.items())),
            "rejected_firmware": firmware.counters.rejected,
            "rejected_plant": plant_node.rejected,
            "corrupted_accepted": injector.stats.corrupted_accepted,
            "left_running_s": left,
            "fault_at_stop": self.fault,
            "time_to_safe_state_s": None if left is None or not self.plan.stop_due
            else round(left - self.plan.start_s, 4),
            "since_last_host_command_s": None if left is None or self.last_host_s is None
            or not math.isfinite(self.last_host_s) else round(left - self.last_host_s, 4),
            "final_state": firmware.state.value,
            "final_fault": firmware.fault.value,
        }
