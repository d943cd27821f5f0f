"""What a run is: the :class:`Scenario`, its set-up (seeded plant, recorder, collectors),
its limits and its result. Every runner starts here."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import can

from dbc import Codec, load_codec
from firmware_model import Firmware
from firmware_model.firmware import Counters, Fault, State
from firmware_model.ports import BusPort
from hil.analysis.estimation import EstimationCollector
from hil.analysis.recorder import Recorder, open_log
from hil.analysis.reports import RunReport
from hil.analysis.series import ReportCollector, SeriesSetup
from hil.faults.plan import FaultPlan
from hil.mission import Mission, MissionConfig, MissionController, MissionHost
from hil.nodes import HostNode, PlantNode
from hil.overrides import apply_network_overrides
from hil.plant_setup import build_plant, check_plant_options
from hil.wiring import control_period_s, estimator_config_for, firmware_config_from
from inpipe.errors import ConfigError
from sim_plant import PAPER_ROBOT, Plant, RobotParams, load_network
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
    #: free on the wall clock (hil.runners.wallclock).
    clock: str = "sim"
    #: Put only what the robot sends on the bus (no SIM_* frame); wall clock only.
    robot_frames_only: bool = False
    #: Give the firmware the pipe map for map-matched localisation (``--no-map``: False).
    map_matching: bool = True
    #: The operator's mission (``--mission``, hil.mission); None: arm and drive at the
    #: target to the network's end.
    mission: Mission | None = None

    def validate(self) -> None:
        if self.clock not in CLOCKS:
            raise ConfigError(f"unknown clock {self.clock!r} (choose from {', '.join(CLOCKS)})")
        if self.robot_frames_only and self.clock != "wall":
            raise ConfigError("robot frames only needs the wall clock (--clock wall): "
                              "lockstep runs on SIM_Sync")
        if self.faults is not None and self.clock != "sim":
            raise ConfigError("fault plans run in lockstep only (--clock sim)")
        check_plant_options(self.orientation_deg, self.differential)

    @property
    def target(self) -> float:
        return self.params.nominal_track_speed_mm_s if self.target_mm_s is None \
            else self.target_mm_s


@dataclass
class RunResult:
    """A run's report and what it was computed from."""

    report: RunReport
    collector: ReportCollector
    network: Network
    firmware: Firmware
    #: The firmware's estimates against the truth, cycle by cycle (the plot's panels).
    estimation: EstimationCollector | None = None


Progress = Callable[[float, float], None]  # (fraction of travel done, sim time)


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
    limits: RunLimits


class FirmwareOutcome(Protocol):
    """What the report needs of the firmware: a :class:`Firmware`, or (separate
    processes) its last state as seen on the bus."""

    @property
    def state(self) -> State: ...

    @property
    def fault(self) -> Fault: ...

    @property
    def counters(self) -> Counters: ...


def prepare_run(scenario: Scenario, codec: Codec | None, log_path: Path | None, *,
                keep_series: bool = False) -> RunSetup:
    """The seeded plant, the recorder (log writer and report collectors) of a run;
    ``keep_series``: the collectors keep every cycle too (for a plot)."""
    scenario.validate()
    codec = codec or load_codec()
    network = load_network(scenario.network)
    plant = build_plant(network, scenario.params, scenario.orientation_deg,
                        scenario.differential, scenario.seed)
    params = plant.params
    period = control_period_s(codec)
    log = open_log(log_path) if log_path is not None else None
    wall = scenario.clock == "wall"
    figures = SeriesSetup.for_run(network, params, scenario.target)
    collector = ReportCollector(codec, sample_on=(
        "SIM_Sync" if not wall else
        "PLANT_TrackEncoders" if scenario.robot_frames_only else "SIM_TruthSlip"),
        setup=figures, keep_series=keep_series)
    estimation = EstimationCollector(codec, figures,
                                     "PLANT_MotorEncoder" if wall else "SIM_Sync",
                                     keep_series=keep_series)
    recorder = Recorder([collector, estimation], log, codec)
    return RunSetup(codec, network, params, plant, period, collector, estimation, recorder,
                    run_limits(scenario, plant, period))


def make_plant_node(setup: RunSetup, scenario: Scenario, plant_bus: can.BusABC) -> PlantNode:
    plant_node = PlantNode(setup.plant, plant_bus, setup.codec, setup.period, setup.recorder)
    plant_node.odometer = scenario.odometer
    return plant_node


def make_host(setup: RunSetup, scenario: Scenario, host_bus: can.BusABC,
              disarm_at_s: float | None = None) -> HostNode:
    """The run's host: the scenario's mission when it has one (from the robot's entry
    position, at the scenario's target speed), else arm and drive at the target."""
    if scenario.mission is None:
        return HostNode(host_bus, setup.codec, scenario.target, disarm_at_s)
    return mission_host(scenario.mission, setup.codec, host_bus, setup.plant.start_mm,
                        scenario.target)


def mission_host(mission: Mission, codec: Codec, bus: can.BusABC, entry_mm: float,
                 cruise_mm_s: float) -> MissionHost:
    """A host that drives ``mission`` from ``entry_mm`` at ``cruise_mm_s``."""
    return MissionHost(bus, codec, MissionController(
        mission, MissionConfig(entry_mm=entry_mm, cruise_mm_s=cruise_mm_s)))


def standalone_mission_host(scenario: Scenario, mission: Mission, codec: Codec,
                            bus: can.BusABC) -> MissionHost:
    """The mission host of a host process (``inpipe host --mission``), without a plant:
    the entry and the network's end from the scenario's network and robot length (the
    plant's own rule), the mission checked against them."""
    network, entry = network_and_entry(scenario)
    mission.check_range(entry, network.length_mm - entry)
    return mission_host(mission, codec, bus, entry, scenario.target)


def network_and_entry(scenario: Scenario) -> tuple[Network, float]:
    """The scenario's network and where the robot's centre is at its entry (half the
    robot's length: the plant's start), for a host without a plant."""
    network = load_network(scenario.network)
    params = apply_network_overrides(scenario.params, network)
    return network, params.robot_length_mm / 2.0


def make_firmware(scenario: Scenario, params: RobotParams, network: Network, codec: Codec,
                  fw_bus: BusPort) -> Firmware:
    """The firmware as a run configures it (calibration and estimator from the plant's
    parameters and network)."""
    estimator = estimator_config_for(params, network, scenario.differential,
                                     scenario.map_matching)
    return Firmware(fw_bus, firmware_config_from(
        params, codec, scenario.differential, scenario.odometer, estimator=estimator), codec)


#: Time a mission step may take besides its travel or wait, for the run's cycle limit:
#: an ARM's standstill calibration hold (3 s), the ramps and the settling.
MISSION_STEP_OVERHEAD_S = 5.0


@dataclass(frozen=True)
class RunLimits:
    """How far a run goes and how long it may take."""

    travel_mm: float
    theory_time_s: float
    max_cycles: int


def run_limits(scenario: Scenario, plant: Plant, period: float) -> RunLimits:
    """Travel, theoretical traverse time and the cycle limit of a run."""
    travel = plant.end_mm - plant.start_mm
    theory_time = travel / scenario.target
    budget = theory_time
    if scenario.mission is not None:
        scenario.mission.check_range(plant.start_mm, plant.end_mm)
        budget = scenario.mission.budget_s(plant.start_mm, scenario.target,
                                           MISSION_STEP_OVERHEAD_S)
    max_cycles = int(scenario.time_limit_factor * budget / period) + 100
    return RunLimits(travel, theory_time, max_cycles)


