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
from typing import Any, Protocol

import can
import numpy as np

from dbc import Codec, load_codec
from firmware_model import Firmware
from firmware_model.firmware import Counters, Fault, State
from firmware_model.ports import BusPort
from hil.buses import DEFAULT_INTERFACE, fresh_virtual_channel, open_node_bus
from hil.drivers import LockstepDriver
from hil.estimation import EstimationCollector, estimation_metrics, estimator_config_for
from hil.faults import FaultInjector, FaultPlan, FaultyBus
from hil.nodes import HostNode, PlantNode
from hil.overrides import apply_network_overrides
from hil.provenance import report_provenance
from hil.recorder import Recorder, open_log
from hil.report import ReportCollector, robot_frames_report, section_rows
from hil.wiring import control_period_s, firmware_config_from
from inpipe.errors import ConfigError, WaitTimeoutError
from sim_plant import DIFFERENTIALS, PAPER_ROBOT, DriveInput, Plant, RobotParams, load_network
from sim_plant.network import Network

#: The run's clocks (``--clock``).
CLOCKS = ("sim", "wall")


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
    #: Faults injected into every node's transmissions (hil.faults); None: a clean bus.
    faults: FaultPlan | None = None
    #: "sim": lockstep, the plant's SIM_Sync is the clock; "wall": every node runs
    #: free on the wall clock (hil.freerun).
    clock: str = "sim"
    #: Put only what the robot sends on the bus (no SIM_* frame); wall clock only.
    robot_frames_only: bool = False
    #: Give the firmware the pipe map for map-matched localisation (``--no-map``: False).
    map_matching: bool = True

    def validate(self) -> None:
        if self.clock not in CLOCKS:
            raise ConfigError(f"unknown clock {self.clock!r} (choose from {', '.join(CLOCKS)})")
        if self.robot_frames_only and self.clock != "wall":
            raise ConfigError("robot frames only needs the wall clock (--clock wall): "
                              "lockstep runs on SIM_Sync")
        if self.faults is not None and self.clock != "sim":
            raise ConfigError("fault plans run in lockstep only (--clock sim)")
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
    #: The firmware's estimates against the truth, cycle by cycle (the plot's panels).
    estimation: EstimationCollector | None = None


Progress = Callable[[float, float], None]  # (fraction of travel done, sim time)


@dataclass
class CycleEnd:
    """The end of every lockstep cycle, for the single-process and the plant-process
    loops alike: integrate the period, decide whether the run ends, report progress
    every 10 % of the travel."""

    plant: Plant
    travel_mm: float
    progress: Progress | None
    _next: float = 0.1
    #: True motion (the plant's state, not the clipped truth frames): the fastest the
    #: body went, and the furthest it went back from its furthest point once driven.
    max_speed_mm_s: float = 0.0
    max_reverse_mm: float = 0.0
    _peak_mm: float | None = None

    def close(self, node: PlantNode, safe_stopped: Callable[[float], bool]) -> str | None:
        """Integrate the cycle; the run's outcome if it ends here, else ``None``."""
        node.integrate()
        return self.check(safe_stopped, driven=not node.drive.brake)

    def check(self, safe_stopped: Callable[[float], bool], driven: bool = False) -> str | None:
        """The run's outcome if it ends at the plant's time now, else ``None``;
        ``driven``: the power stage drives the motor now."""
        plant = self.plant
        position = plant.state.position_mm
        self.max_speed_mm_s = max(self.max_speed_mm_s, abs(plant.state.body_speed_m_s) * 1e3)
        if self._peak_mm is not None or driven:
            self._peak_mm = max(self._peak_mm or position, position)
            self.max_reverse_mm = max(self.max_reverse_mm, self._peak_mm - position)
        if plant.finished:
            return "completed"
        if safe_stopped(plant.time_s):
            return "safe_stop"
        done = (plant.state.position_mm - plant.start_mm) / self.travel_mm
        if self.progress is not None and done >= self._next:
            self.progress(done, plant.time_s)
            self._next += 0.1
        return None


def run_lockstep(
    scenario: Scenario,
    *,
    interface: str = DEFAULT_INTERFACE,
    channel: str | None = None,
    log_path: Path | None = None,
    codec: Codec | None = None,
    progress: Progress | None = None,
    bitrate: int | None = None,
) -> RunResult:
    """Run ``scenario`` to its end in lockstep and return the report (``bitrate`` goes
    to the interfaces that set one). The log replaces ``log_path`` only when the run
    ends; a run that raises leaves an existing file there as it was."""
    setup = prepare_run(scenario, codec, log_path)
    try:
        return _run_lockstep(scenario, setup, interface, channel, progress, bitrate)
    except BaseException:
        setup.recorder.abort()
        raise


def _run_lockstep(scenario: Scenario, setup: RunSetup, interface: str, channel: str | None,
                  progress: Progress | None, bitrate: int | None) -> RunResult:
    codec, network, params, plant, period = (setup.codec, setup.network, setup.params,
                                             setup.plant, setup.period)
    collector, recorder = setup.collector, setup.recorder
    if interface == "virtual" and channel is None:
        channel = fresh_virtual_channel()
    buses: list[can.BusABC] = [open_node_bus(node, codec, interface, channel, bitrate,
                                             receive_own_messages=False)
                               for node in ("PLANT", "HOST", "FW")]
    injector = None
    if scenario.faults is not None:  # own RNG stream: the plant's noise stays the same
        injector = FaultInjector(scenario.faults, np.random.default_rng([scenario.seed, 5]),
                                 codec, clock=lambda: plant.time_s)
        injector.track_receivers = interface == "virtual"
        buses = [FaultyBus(b, injector) for b in buses]
    #: The safe-stop rule and the truth-side safety figures, in every run.
    watch = FaultWatch(scenario.faults or FaultPlan("none"))
    wall0 = time.perf_counter()
    try:
        plant_bus, host_bus, fw_bus = buses
        plant_node = make_plant_node(setup, scenario, plant_bus)
        host = HostNode(host_bus, codec, scenario.target,
                        None if scenario.faults is None else scenario.faults.disarm_at_s)
        firmware = make_firmware(scenario, params, network, codec, fw_bus)
        driver = LockstepDriver(firmware, fw_bus)
        if isinstance(fw_bus, FaultyBus) and isinstance(plant_bus, FaultyBus):
            firmware.on_accept, firmware.on_reject = fw_bus.accepted, fw_bus.rejected
            plant_node.on_accept, plant_node.on_reject = plant_bus.accepted, plant_bus.rejected
        travel, _, max_cycles = run_limits(scenario, plant, period)
        ends = CycleEnd(plant, travel, progress)

        def safe_stopped(now: float) -> bool:
            return watch.update(firmware, now, host)

        outcome = "timeout"
        missed = 0
        for _ in range(max_cycles):
            plant_node.send_cycle()
            host.poll()
            if injector is not None:
                injector.driving = firmware.state in (State.RUNNING, State.STOPPING)
            driver.poll()
            try:
                plant_node.wait_command(timeout_s=0.0 if interface == "virtual" else 1.0)
                missed = 0
            except WaitTimeoutError:
                if scenario.faults is None:
                    raise
                missed += 1  # the power stage holds the last command, then brakes
                if missed * period > params.power_stage_timeout_s:
                    plant_node.drive = DriveInput(brake=True)
            end = ends.close(plant_node, safe_stopped)
            if end is not None:
                outcome = end
                break
    finally:
        for bus in buses:
            bus.shutdown()
    recorder.close()
    wall = time.perf_counter() - wall0
    report = build_report(scenario, setup, outcome, host.first_command_s, firmware, wall)
    extra: dict[str, Any] = {}
    report["safety"] = safety_figures(ends)
    if injector is not None:
        extra = watch.summary(injector, firmware, plant_node, ends)
        report["faults"] = extra
    return RunResult(report, collector, network, firmware, extra, setup.estimation)


@dataclass
class RunSetup:
    """What a run's plant side is made of, before any bus is opened."""

    codec: Codec
    network: Network
    params: RobotParams
    plant: Plant
    period: float
    collector: ReportCollector
    estimation: EstimationCollector
    recorder: Recorder


class FirmwareOutcome(Protocol):
    """What the report needs of the firmware: a :class:`Firmware`, or (separate
    processes) its last state as seen on the bus."""

    @property
    def state(self) -> State: ...

    @property
    def fault(self) -> Fault: ...

    @property
    def counters(self) -> Counters: ...


def prepare_run(scenario: Scenario, codec: Codec | None, log_path: Path | None) -> RunSetup:
    """The seeded plant, the recorder (log writer and report collectors) of a run."""
    scenario.validate()
    codec = codec or load_codec()
    network = load_network(scenario.network)
    params = apply_network_overrides(scenario.params, network).validate()
    rng = np.random.default_rng(scenario.seed)
    plant = Plant(params, network, scenario.orientation_deg % 360.0, scenario.differential,
                  rng)
    period = control_period_s(codec)
    log = open_log(log_path) if log_path is not None else None
    wall = scenario.clock == "wall"
    collector = ReportCollector(codec, sample_on=(
        "SIM_Sync" if not wall else
        "PLANT_TrackEncoders" if scenario.robot_frames_only else "SIM_TruthSlip"))
    estimation = EstimationCollector(codec, "PLANT_MotorEncoder" if wall else "SIM_Sync")
    recorder = Recorder([collector, estimation], log)
    return RunSetup(codec, network, params, plant, period, collector, estimation, recorder)


def make_plant_node(setup: RunSetup, scenario: Scenario, plant_bus: can.BusABC) -> PlantNode:
    plant_node = PlantNode(setup.plant, plant_bus, setup.codec, setup.period, setup.recorder)
    plant_node.odometer = scenario.odometer
    return plant_node


def make_firmware(scenario: Scenario, params: RobotParams, network: Network, codec: Codec,
                  fw_bus: BusPort) -> Firmware:
    """The firmware as a run configures it (calibration and estimator from the plant's
    parameters and network)."""
    estimator = estimator_config_for(params, network, scenario.differential,
                                     scenario.map_matching)
    return Firmware(fw_bus, firmware_config_from(
        params, codec, scenario.differential, scenario.odometer, estimator=estimator), codec)


def run_limits(scenario: Scenario, plant: Plant, period: float) -> tuple[float, float, int]:
    """Travel [mm], theoretical traverse time [s] and the cycle limit of a run."""
    travel = plant.end_mm - plant.start_mm
    theory_time = travel / scenario.target
    max_cycles = int(scenario.time_limit_factor * theory_time / period) + 100
    return travel, theory_time, max_cycles


def build_report(scenario: Scenario, setup: RunSetup, outcome: str,
                 first_command_s: float | None, firmware: FirmwareOutcome,
                 wall: float) -> dict[str, Any]:
    """The report, from the recorded frames; ``wall_time_s`` and ``real_time_factor``
    are its only wall-clock entries."""
    network, params, plant = setup.network, setup.params, setup.plant
    collector, estimation = setup.collector, setup.estimation
    travel, theory_time, _ = run_limits(scenario, plant, setup.period)
    # the traverse runs from the cycle the firmware entered RUNNING (its first drive
    # command, after the standstill calibration hold), else from the first speed command
    start = collector.drive_start_s if collector.drive_start_s is not None else \
        (first_command_s or 0.0)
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
        "traverse_start_s": round(start, 3),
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
        **report_provenance(params, setup.codec.path),
        "estimation": estimation_metrics(estimation, params, scenario.target, network),
        **(robot_frames_report(collector, params, scenario.target)
           if scenario.robot_frames_only else {}),
        "sim_time_s": round(sim_time, 3),
        "wall_time_s": round(wall, 3),
        "real_time_factor": round(sim_time / wall, 2) if wall > 0 else None,
    }
    return report


def safety_figures(ends: CycleEnd) -> dict[str, Any]:
    """The report's ``safety`` section: the plant's true motion."""
    return {"max_true_speed_mm_s": round(ends.max_speed_mm_s, 3),
            "max_reverse_mm": round(ends.max_reverse_mm, 3)}


class FaultWatch:
    """Follows the firmware's state and the plant's true motion during a faulted run
    (simulated time only)."""

    #: A run ends as a safe stop once the firmware has been in FAULT this long (or, after
    #: the operator's DISARM, stopped in IDLE or FAULT this long).
    SETTLE_S = 2.0

    def __init__(self, plan: FaultPlan) -> None:
        self.plan = plan
        self.was_running = False
        self.left_running_s: float | None = None
        self.last_host_s: float | None = None
        self.fault_since: float | None = None
        self.fault: str = "NONE"
        self.fault_latched_s: float | None = None
        self.drove_without_arm = False
        self._driving = False
        self._host_before = -math.inf  # last host command accepted before this step

    def update(self, firmware: Firmware, now: float, host: HostNode) -> bool:
        self._drive_check(firmware, host)
        state = firmware.state.value
        if firmware.fault_latched and self.fault_latched_s is None:
            self.fault_latched_s = firmware.now
        if state == "RUNNING":
            self.was_running = True
        elif self.was_running and self.left_running_s is None and \
                firmware.now >= self.plan.start_s:
            self.left_running_s = firmware.now
            self.last_host_s = self._host_before
            self.fault = firmware.fault.value
        self._host_before = firmware.last_host_command_s
        disarmed = self.plan.disarm_at_s is not None and now >= self.plan.disarm_at_s
        if state == "FAULT" or (disarmed and state == "IDLE"):
            self.fault_since = now if self.fault_since is None else self.fault_since
            return now - self.fault_since >= self.SETTLE_S
        self.fault_since = None
        return False

    def _drive_check(self, firmware: Firmware, host: HostNode) -> None:
        """Whether the motor began to drive when the operator's last action was not an
        ARM (no ARM yet, or a DISARM since)."""
        driving = firmware.state in (State.RUNNING, State.STOPPING)
        if driving and not self._driving and (not host.actions or host.actions[-1][1] != "ARM"):
            self.drove_without_arm = True
        self._driving = driving

    def summary(self, injector: FaultInjector, firmware: Firmware,
                plant_node: PlantNode, ends: CycleEnd) -> dict[str, Any]:
        left = self.left_running_s
        stats = injector.stats
        first = injector.first_injection_s
        return {
            "plan": self.plan.name,
            "stop_due": self.plan.stop_due,
            "fault_start_s": self.plan.start_s,
            "first_injection_s": first,
            "injected": stats.total,
            "injected_by_kind": dict(sorted(stats.injected.items())),
            "injected_frames": stats.injected_frames,
            "injected_accepted": stats.injected_accepted,
            "injected_accepted_driving": stats.injected_accepted_driving,
            "injected_rejected": stats.injected_rejected,
            "collateral_rejected": stats.collateral_rejected,
            "rejected_firmware": firmware.counters.rejected,
            "rejected_stale": firmware.counters.rejected_stale,
            "rejected_plant": plant_node.rejected,
            "corrupted_accepted": stats.corrupted_accepted,
            "fault_latched_s": self.fault_latched_s,
            "time_to_fault_s": None if self.fault_latched_s is None or first is None
            else round(max(0.0, self.fault_latched_s - first), 4),
            **safety_figures(ends),
            "drove_without_arm": self.drove_without_arm,
            "left_running_s": left,
            "fault_at_stop": self.fault,
            "time_to_safe_state_s": None if left is None or not self.plan.stop_due
            else round(left - self.plan.start_s, 4),
            "since_last_host_command_s": None if left is None or self.last_host_s is None
            or not math.isfinite(self.last_host_s) else round(left - self.last_host_s, 4),
            "final_state": firmware.state.value,
            "final_fault": firmware.fault.value,
        }
