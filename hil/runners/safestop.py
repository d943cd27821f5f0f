"""How a run ends, in every runner: the end-of-cycle check (completed, safe stop, progress),
the safe-stop rule and the truth-side safety figures."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import can

from dbc import Codec, Decoded
from firmware_model import Firmware
from firmware_model.firmware import Counters, Fault, State
from hil.analysis.recorder import DecodingListener
from hil.analysis.reports import FaultFigures, SafetyFigures
from hil.faults.injector import FaultInjector
from hil.faults.plan import FaultPlan
from hil.nodes import HostNode, PlantNode
from hil.scenario import Progress
from sim_plant import Plant


@dataclass
class SafeStopRule:
    """A run ends as a safe stop once the firmware has been in FAULT for ``settle_s`` of
    simulated time, or, after the operator's DISARM, stopped in IDLE or FAULT that long.
    Every runner applies this one rule."""

    settle_s: float = 2.0
    _since: float | None = None

    def update(self, now_s: float, state: State, disarmed: bool) -> bool:
        """Whether the run ends as a safe stop at ``now_s``."""
        if state is State.FAULT or (disarmed and state is State.IDLE):
            self._since = now_s if self._since is None else self._since
            return now_s - self._since >= self.settle_s
        self._since = None
        return False


class MissionEnd(Protocol):
    """A mission run's end (hil.mission.MissionController in the host's process,
    :class:`FirmwareWatch` in a plant's own): over, and aborted why (None: completed)."""

    @property
    def finished(self) -> bool: ...

    @property
    def aborted(self) -> str | None: ...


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
    #: A mission run ends when the mission has (not at the network's end): completed
    #: when every step was, a safe stop when it was aborted.
    mission: MissionEnd | None = None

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
        if self.mission is not None:
            if self.mission.finished:
                return "completed" if self.mission.aborted is None else "safe_stop"
        elif plant.finished:
            return "completed"
        if safe_stopped(plant.time_s):
            return "safe_stop"
        done = (plant.state.position_mm - plant.start_mm) / self.travel_mm
        if self.progress is not None and done >= self._next:
            self.progress(done, plant.time_s)
            self._next += 0.1
        return None



def safety_figures(ends: CycleEnd) -> SafetyFigures:
    """The report's ``safety`` section: the plant's true motion."""
    return SafetyFigures(max_true_speed_mm_s=round(ends.max_speed_mm_s, 3),
                         max_reverse_mm=round(ends.max_reverse_mm, 3))


class FaultWatch:
    """Follows the firmware's state and the plant's true motion during a faulted run
    (simulated time only)."""

    def __init__(self, plan: FaultPlan) -> None:
        self.plan = plan
        self.was_running = False
        self.left_running_s: float | None = None
        self.last_host_s: float | None = None
        self.rule = SafeStopRule()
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
        return self.rule.update(now, firmware.state, disarmed)

    def _drive_check(self, firmware: Firmware, host: HostNode) -> None:
        """Whether the motor began to drive when the operator's last action was not an
        ARM (no ARM yet, or a DISARM since)."""
        driving = firmware.state in (State.RUNNING, State.STOPPING)
        if driving and not self._driving and (not host.actions or host.actions[-1][1] != "ARM"):
            self.drove_without_arm = True
        self._driving = driving

    def summary(self, injector: FaultInjector, firmware: Firmware,
                plant_node: PlantNode, ends: CycleEnd) -> FaultFigures:
        left = self.left_running_s
        stats = injector.stats
        first = injector.first_injection_s
        safety = safety_figures(ends)
        return FaultFigures(
            plan=self.plan.name,
            stop_due=self.plan.stop_due,
            fault_start_s=self.plan.start_s,
            first_injection_s=first,
            injected=stats.total,
            injected_by_kind=dict(sorted(stats.injected.items())),
            injected_frames=stats.injected_frames,
            injected_accepted=stats.injected_accepted,
            injected_accepted_driving=stats.injected_accepted_driving,
            injected_rejected=stats.injected_rejected,
            collateral_rejected=stats.collateral_rejected,
            rejected_firmware=firmware.counters.rejected,
            rejected_stale=firmware.counters.rejected_stale,
            rejected_plant=plant_node.rejected,
            corrupted_accepted=stats.corrupted_accepted,
            fault_latched_s=self.fault_latched_s,
            time_to_fault_s=None if self.fault_latched_s is None or first is None
            else round(max(0.0, self.fault_latched_s - first), 4),
            max_true_speed_mm_s=safety.max_true_speed_mm_s,
            max_reverse_mm=safety.max_reverse_mm,
            drove_without_arm=self.drove_without_arm,
            drive_after_brake=plant_node.drive_refused,
            left_running_s=left,
            fault_at_stop=self.fault,
            time_to_safe_state_s=None if left is None or not self.plan.stop_due
            else round(left - self.plan.start_s, 4),
            since_last_host_command_s=None if left is None or self.last_host_s is None
            or not math.isfinite(self.last_host_s) else round(left - self.last_host_s, 4),
            final_state=firmware.state.value,
            final_fault=firmware.fault.value,
        )


@dataclass
class FirmwareWatch(DecodingListener):
    """The firmware as the plant sees it on the bus: a recorder sink that follows
    FW_Heartbeat (state, fault), FW_Status (rejected frames) and the host's first
    speed command. It stands in for the firmware object in the report."""

    codec: Codec
    state: State = State.BOOT
    fault: Fault = Fault.NONE
    counters: Counters = field(default_factory=Counters)
    first_command_s: float | None = None
    rule: SafeStopRule = field(default_factory=lambda: SafeStopRule())
    cycle_time_s: float = 0.0
    _ids: dict[int, str] = field(default_factory=dict)
    #: A mission's plant (``inpipe plant --mission``): the run ends (``finished``) once
    #: the host's DISARM has stood with the firmware IDLE for the rule's settle time,
    #: not at the network's end; a FAULT ends it as a safe stop.
    host_disarming: bool = False
    finished: bool = False
    aborted: str | None = None
    end_rule: SafeStopRule = field(default_factory=lambda: SafeStopRule())

    def __post_init__(self) -> None:
        self._ids = {self.codec.info(n).frame_id: n
                     for n in ("FW_Heartbeat", "FW_Status", "HOST_Command")}
        self._states = self.codec.choices("FW_Heartbeat", "State")
        self._faults = self.codec.choices("FW_Heartbeat", "Fault")
        self._requests = self.codec.choices("HOST_Command", "Request")

    def on_frame(self, msg: can.Message, d: Decoded | None) -> None:
        if d is None or msg.arbitration_id not in self._ids:
            return
        if d.name == "FW_Heartbeat":
            self.state = State(self._states.get(int(d.signals["State"]), "BOOT"))
            self.fault = Fault(self._faults.get(int(d.signals["Fault"]), "NONE"))
        elif d.name == "FW_Status":
            self.counters = Counters(rejected_decode=int(d.signals["RejectedFrames"]))
        else:
            self.host_disarming = self._requests.get(int(d.signals["Request"])) == "DISARM"
            if self.first_command_s is None and float(d.signals["TargetSpeed"]) != 0.0:
                self.first_command_s = self.cycle_time_s

    def safe_stopped(self, now_s: float) -> bool:
        idle = self.state is State.IDLE
        if self.end_rule.update(now_s, self.state, self.host_disarming) and idle:
            self.finished = True
        return self.rule.update(now_s, self.state, disarmed=False)
