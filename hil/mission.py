"""Missions: the operator's actions as a file, and the host-side controller that drives
them on the firmware's distance estimate.

A mission file is TOML, a list of ``[[step]]`` tables, each with exactly one action::

    [[step]]
    goto = 1879.0        # mm: drive to this position of the robot's centre along the
                         # network (the report's final_position_mm), stop there
    [[step]]
    wait_s = 5.0         # s: stand still
    [[step]]
    speed = 40.0         # mm/s: the cruise speed of the moves after this step
    [[step]]
    back_out = true      # drive back to the entry (where the centre started)

:class:`MissionController` is the host's side of a mission: consulted once per command
period with what the host has read from the bus (:class:`RobotView`: the heartbeat's
state and fault, the firmware's FW_MapEstimate, or without the map FW_OdometryEstimate
from the entry), it answers with the request and the target speed to send
(:class:`MissionCommand`). A move cruises, then follows a deceleration ramp
(``v = sqrt(2 a d)`` of the distance ``d`` still to go, never below a creep speed),
commands 0 once within ``stop_window_mm`` or past the goal, and is reached when the
estimated speed has stayed below ``settled_mm_s`` for ``settle_s``. Any fault, or
:meth:`MissionController.abort` (the operator's DISARM), aborts the mission: the rest of
its steps are skipped and the host requests DISARM from then on. Safety stays in the
firmware: the controller only ever asks.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from dbc import Codec, Decoded, Unwrap
from hil.analysis.reports import MissionReport, StepOutcome
from hil.nodes import HostNode
from inpipe.errors import ConfigError
from sim_plant.network import Network

#: The step actions, each a key of a ``[[step]]`` table.
ACTIONS = ("goto", "wait_s", "speed", "back_out")
#: Fastest cruise a mission may ask for (mm/s): HOST_Command.TargetSpeed's range; the
#: firmware clamps anything above its own limit and says so.
MAX_SPEED_MM_S = 300.0


@dataclass(frozen=True)
class Step:
    """One action of a mission: ``goto`` (mm), ``wait_s`` (s), ``speed`` (mm/s) or
    ``back_out`` (value 0)."""

    action: str
    value: float = 0.0

    def describe(self) -> str:
        if self.action == "back_out":
            return "back out"
        unit = {"goto": "mm", "wait_s": "s", "speed": "mm/s"}[self.action]
        return f"{self.action} {self.value:g} {unit}"


@dataclass(frozen=True)
class Mission:
    """A validated mission: its steps in order and where they came from."""

    steps: tuple[Step, ...]
    source: str = "<mission>"

    def check_range(self, low_mm: float, high_mm: float) -> None:
        """Every ``goto`` within ``[low_mm, high_mm]`` (where the robot's centre can be
        on the network), else a one-line error naming the step."""
        for i, step in enumerate(self.steps, 1):
            if step.action == "goto" and not low_mm - 1e-9 <= step.value <= high_mm + 1e-9:
                raise ConfigError(f"{self.source}: step {i}: goto {step.value:g} mm is off "
                                  f"the network (the robot's centre goes from "
                                  f"{low_mm:.2f} to {high_mm:.2f} mm)")

    def budget_s(self, entry_mm: float, cruise_mm_s: float, overhead_s: float) -> float:
        """A generous duration of the mission: every move at the slowest cruise it may
        have, every wait, and ``overhead_s`` per step (arming, ramps, settling)."""
        position, speed, total = entry_mm, cruise_mm_s, 0.0
        slowest = speed
        for step in self.steps:
            if step.action == "speed":
                speed = step.value
                slowest = min(slowest, speed)
            elif step.action in ("goto", "back_out"):
                goal = step.value if step.action == "goto" else entry_mm
                total += abs(goal - position) / slowest
                position = goal
            elif step.action == "wait_s":
                total += step.value
            total += overhead_s
        return total


def parse_mission(data: Mapping[str, Any], source: str) -> Mission:
    """A mission from a decoded TOML document; one-line :class:`ConfigError` naming
    ``source`` and the step for anything wrong."""
    unknown = sorted(set(data) - {"step", "name", "description"})
    if unknown:
        raise ConfigError(f"{source}: unknown key {unknown[0]!r} (a mission has "
                          "[[step]] tables, and optionally name and description)")
    raw = data.get("step")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(f"{source}: no [[step]] table (a mission is a list of steps, "
                          f"each with one of {', '.join(ACTIONS)})")
    return Mission(tuple(_parse_step(item, f"{source}: step {i}")
                         for i, item in enumerate(raw, 1)), source)


def _parse_step(item: Any, where: str) -> Step:
    if not isinstance(item, dict):
        raise ConfigError(f"{where}: not a table")
    keys = [k for k in item if k in ACTIONS]
    others = sorted(set(item) - set(ACTIONS))
    if others:
        raise ConfigError(f"{where}: unknown key {others[0]!r} (one of "
                          f"{', '.join(ACTIONS)})")
    if len(keys) != 1:
        raise ConfigError(f"{where}: needs exactly one of {', '.join(ACTIONS)}, got "
                          f"{', '.join(keys) if keys else 'none'}")
    action = keys[0]
    value = item[action]
    if action == "back_out":
        if value is not True:
            raise ConfigError(f"{where}: back_out must be true, got {value!r}")
        return Step(action)
    if isinstance(value, bool) or not isinstance(value, int | float) or \
            not math.isfinite(value):
        raise ConfigError(f"{where}: {action} must be a finite number, got {value!r}")
    value = float(value)
    if action == "speed" and not 0.0 < value <= MAX_SPEED_MM_S:
        raise ConfigError(f"{where}: speed must be > 0 and <= {MAX_SPEED_MM_S:g} mm/s "
                          f"(a move's direction comes from its goal), got {value:g}")
    if action in ("goto", "wait_s") and value < 0.0:
        raise ConfigError(f"{where}: {action} must be >= 0, got {value:g}")
    return Step(action, value)


def load_mission(path: str | Path) -> Mission:
    """A mission file (see the module's docstring)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read mission file: "
                          f"{getattr(err, 'strerror', None) or err}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    return parse_mission(data, str(path))


@dataclass(frozen=True)
class MissionConfig:
    """How the controller drives. Distances in mm along the network, speeds in mm/s."""

    #: Where the robot's centre is at the entry (the odometry's zero; the back-out goal).
    entry_mm: float
    #: Cruise speed of the moves until a ``speed`` step changes it.
    cruise_mm_s: float
    #: The host's deceleration ramp: below the firmware's acceleration limit
    #: (FirmwareConfig.accel_limit_mm_s2, 100) so the firmware's reference follows it.
    decel_mm_s2: float = 40.0
    #: Slowest speed of a move while it is still outside its stop window.
    creep_mm_s: float = 3.0
    #: Command 0 once the goal is this close (or passed).
    stop_window_mm: float = 0.3
    #: A move is over once the estimated speed stayed below this for ``settle_s``.
    settled_mm_s: float = 0.5
    settle_s: float = 0.3
    #: At the mission's end hold the robot under speed control at 0 (the console's
    #: go-to: the operator decides when to DISARM) instead of a DISARM.
    hold_at_end: bool = False

    def __post_init__(self) -> None:
        for name in ("cruise_mm_s", "decel_mm_s2", "creep_mm_s", "stop_window_mm",
                     "settled_mm_s", "settle_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"mission {name}: must be > 0, got {value}")


@dataclass(frozen=True)
class RobotView:
    """What the host has read from the bus: the heartbeat's state and fault names
    (None: no heartbeat yet), the firmware's estimate of the robot centre's position
    along the network and of its speed (None: no estimate yet)."""

    state: str | None
    fault: str | None
    position_mm: float | None
    speed_mm_s: float | None
    #: The simulator's true position (SIM_TruthBody), for the report only; None on a
    #: real robot. The controller never drives on it.
    true_position_mm: float | None = None


@dataclass(frozen=True)
class MissionCommand:
    """The host's next command: ``request`` "ARM" (wanted armed: the host sends it only
    while the firmware is IDLE with a token on offer), "DISARM" or "NONE", and the
    target speed."""

    request: str
    target_mm_s: float


@dataclass
class _Move:
    """A running step's progress."""

    started_s: float
    goal_mm: float | None = None
    direction: float = 0.0
    stopping: bool = False
    still_since: float | None = None


@dataclass
class MissionController:
    """Drives a :class:`Mission` on the firmware's estimate (see the module's docstring);
    :meth:`command` once per command period."""

    mission: Mission
    config: MissionConfig
    outcomes: list[StepOutcome] = field(default_factory=list)
    #: Index of the running step (== len(steps): all done).
    index: int = 0
    #: Why the mission was aborted ("DISARM" or a fault's name); None: not aborted.
    aborted: str | None = None
    #: The mission is over (every step done or the mission aborted) and the host has
    #: seen the firmware stop (IDLE or FAULT after its DISARMs).
    finished: bool = False
    started_s: float | None = None
    ended_s: float | None = None
    #: The direction the firmware has been driven in since it was armed (0: none yet;
    #: a console that drove by hand before hands its own): its plausibility checks
    #: judge motion against the run's direction since the ARM, so the host reverses
    #: through a DISARM, IDLE (braked) and a new ARM.
    direction: float = 0.0
    _cruise: float = 0.0
    _rearm: bool = False
    _move: _Move | None = None
    _last_view: RobotView | None = None

    def __post_init__(self) -> None:
        self._cruise = self.config.cruise_mm_s

    @property
    def over(self) -> bool:
        """No more steps to run (done or aborted): the host requests DISARM."""
        return self.aborted is not None or self.index >= len(self.mission.steps)

    def abort(self, reason: str, now_s: float) -> None:
        """Stop the mission (the operator's DISARM, or a fault): the running step ends
        ``aborted``, the rest ``skipped``."""
        if self.over:
            return
        view = self._last_view or RobotView(None, None, None, None)
        self._record(now_s, "aborted", view, fault=reason)
        for step in self.mission.steps[self.index:]:
            self.outcomes.append(StepOutcome(
                step=len(self.outcomes) + 1, action=step.action, value=step.value,
                status="skipped", goal_mm=None, started_s=None, ended_s=None,
                position_mm=None, true_position_mm=None, fault="NONE"))
        self.index = len(self.mission.steps)
        self.aborted = reason

    def command(self, now_s: float, view: RobotView) -> MissionCommand:
        """The command for this period."""
        self._last_view = view
        if self.started_s is None:
            self.started_s = now_s
        faulted = view.state == "FAULT" or (view.fault not in (None, "NONE"))
        if faulted and not self.over:
            self.abort(view.fault if view.fault not in (None, "NONE") else "FAULT", now_s)
        if not self.over:
            target = self._step(now_s, view)
        if self.over:
            hold = self.aborted is None and self.config.hold_at_end
            if not self.finished and (hold or view.state in ("IDLE", "FAULT")):
                self.finished = True
                self.ended_s = now_s
            return MissionCommand("NONE", 0.0) if hold else MissionCommand("DISARM", 0.0)
        if view.state == "IDLE":
            self._rearm = False
            self.direction = 0.0
        if self._rearm:  # a reversal: end this run first (braked in IDLE), then re-arm
            return MissionCommand("DISARM", 0.0)
        armed = view.state in ("ARMED", "RUNNING")
        if armed and target != 0.0:
            self.direction = math.copysign(1.0, target)
        return MissionCommand("NONE" if armed else "ARM", target if armed else 0.0)

    # -- the steps ---------------------------------------------------------------------
    def _step(self, now_s: float, view: RobotView) -> float:
        """Run the current step (and any that end at once); the target speed."""
        while not self.over:
            step = self.mission.steps[self.index]
            if self._move is None:
                self._move = _Move(now_s)
            if step.action == "speed":
                self._cruise = step.value
                self._record(now_s, "done", view)
                continue
            if step.action == "wait_s":
                if now_s - self._move.started_s + 1e-9 >= step.value:
                    self._record(now_s, "done", view)
                    continue
                return 0.0
            goal = step.value if step.action == "goto" else self.config.entry_mm
            target = self._drive(now_s, view, goal)
            if target is None:
                self._record(now_s, "reached", view)
                continue
            return target
        return 0.0

    def _drive(self, now_s: float, view: RobotView, goal: float) -> float | None:
        """The target speed of a move to ``goal``; None once it is reached."""
        move, cfg = self._move, self.config
        assert move is not None  # set by _step
        move.goal_mm = goal
        if view.position_mm is None or view.state not in ("ARMED", "RUNNING"):
            return 0.0  # not armed yet, or no estimate yet: wait
        left = goal - view.position_mm
        if move.direction == 0.0:
            if abs(left) <= cfg.stop_window_mm:
                move.stopping = True
            move.direction = 1.0 if left >= 0.0 else -1.0
            if not move.stopping and self.direction not in (0.0, move.direction):
                self._rearm = True
        if self._rearm:
            return 0.0
        if not move.stopping and (abs(left) <= cfg.stop_window_mm or
                                  left * move.direction < 0.0):
            move.stopping = True
        if move.stopping:
            speed = abs(view.speed_mm_s or 0.0)
            if speed < cfg.settled_mm_s:
                move.still_since = now_s if move.still_since is None else move.still_since
                if now_s - move.still_since + 1e-9 >= cfg.settle_s:
                    return None
            else:
                move.still_since = None
            return 0.0
        ramp = math.sqrt(2.0 * cfg.decel_mm_s2 * abs(left))
        return move.direction * max(cfg.creep_mm_s, min(self._cruise, ramp))

    def _record(self, now_s: float, status: str, view: RobotView,
                fault: str | None = None) -> None:
        step = self.mission.steps[self.index]
        move = self._move
        goal = None if move is None else move.goal_mm
        self.outcomes.append(StepOutcome(
            step=self.index + 1, action=step.action, value=step.value, status=status,
            goal_mm=None if goal is None else round(goal, 2),
            started_s=None if move is None else round(move.started_s, 3),
            ended_s=round(now_s, 3),
            position_mm=_rounded(view.position_mm),
            true_position_mm=_rounded(view.true_position_mm),
            fault=fault or (view.fault or "NONE")))
        self.index += 1
        self._move = None

    def report(self) -> MissionReport:
        """The mission section of the report: every step's outcome."""
        steps = list(self.outcomes)
        for step in self.mission.steps[len(steps):]:  # never started (the run ended)
            steps.append(StepOutcome(
                step=len(steps) + 1, action=step.action, value=step.value,
                status="not_run", goal_mm=None, started_s=None, ended_s=None,
                position_mm=None, true_position_mm=None, fault="NONE"))
        done = self.aborted is None and self.index >= len(self.mission.steps)
        return MissionReport(
            file=self.mission.source,
            outcome="completed" if done else
            ("aborted" if self.aborted is not None else "unfinished"),
            aborted_by=self.aborted,
            started_s=_rounded(self.started_s, 3),
            ended_s=_rounded(self.ended_s, 3),
            steps=tuple(steps))


def _rounded(value: float | None, digits: int = 2) -> float | None:
    return None if value is None else round(value, digits)


def inspection_mission(network: Network, entry_mm: float, wait_s: float = 5.0) -> Mission:
    """The issue's inspection on ``network``: the middle of its second bend, ``wait_s``
    there, the end of the last straight (the furthest the robot's centre goes: the
    network's length less ``entry_mm``, to 0.01 mm below), back out to the entry."""
    bends = [seg for seg in network.segments if seg.radius_mm is not None]
    if len(bends) < 2:
        raise ConfigError(f"network {network.name}: the inspection needs two bends, "
                          f"it has {len(bends)}")
    bend = bends[1]
    end = math.floor((network.length_mm - entry_mm) * 100.0) / 100.0
    return Mission((Step("goto", round(bend.s_start_mm + bend.length_mm / 2.0, 2)),
                    Step("wait_s", wait_s), Step("goto", end), Step("back_out")),
                   f"inspection of {network.name}")


class MissionHost(HostNode):
    """The host node driving a mission: reads the firmware's estimate frames (and the
    simulator's truth for the report only) and asks its :class:`MissionController` for
    each period's request and target speed; the levels-not-edges protocol, the ARM
    token and the second-host check are the base's."""

    EXTRA_FRAMES: tuple[str, ...] = ("FW_MapEstimate", "FW_OdometryEstimate",
                                     "SIM_TruthBody")

    def __init__(self, bus: can.BusABC, codec: Codec, controller: MissionController) -> None:
        super().__init__(bus, codec, controller.config.cruise_mm_s)
        self.controller = controller
        #: The firmware's estimates: the map-matched network distance when the firmware
        #: has the map (it then sends FW_MapEstimate), else the entry plus the odometry.
        self.map_mm: float | None = None
        self.odometry_mm: float | None = None
        self.speed_mm_s: float | None = None
        self.true_mm: float | None = None
        self._unwrap_map = Unwrap(codec.wrap_span("FW_MapEstimate", "NetworkDistance"))
        self._unwrap_odo = Unwrap(codec.wrap_span("FW_OdometryEstimate", "Distance"))

    def on_frame(self, d: Decoded) -> None:
        if d.name == "FW_MapEstimate":
            self.map_mm = self._unwrap_map(float(d.signals["NetworkDistance"]))
        elif d.name == "FW_OdometryEstimate":
            self.odometry_mm = self._unwrap_odo(float(d.signals["Distance"]))
            self.speed_mm_s = float(d.signals["Speed"])
        elif d.name == "SIM_TruthBody":
            self.true_mm = float(d.signals["Position"])

    @property
    def position_mm(self) -> float | None:
        """The firmware's estimate of the robot centre's position along the network."""
        if self.map_mm is not None:
            return self.map_mm
        if self.odometry_mm is not None:
            return self.controller.config.entry_mm + self.odometry_mm
        return None

    def view(self) -> RobotView:
        return RobotView(self.fw_state, self.fw_fault, self.position_mm, self.speed_mm_s,
                         self.true_mm)

    def decide(self, now_s: float) -> tuple[str, float]:
        command = self.controller.command(now_s, self.view())
        return command.request, command.target_mm_s


def mission_of(host: HostNode) -> MissionController | None:
    """The mission a run's host drives (None: a plain host)."""
    return host.controller if isinstance(host, MissionHost) else None


def mission_report(host: HostNode) -> MissionReport | None:
    """The report's mission section of a run's host (None: no mission)."""
    controller = mission_of(host)
    return None if controller is None else controller.report()


def format_mission(report: MissionReport) -> str:
    """The mission's steps as a table (``inpipe run/host --mission``)."""
    lines = [f"mission {report.file}: {report.outcome}"
             + (f" ({report.aborted_by})" if report.aborted_by else ""),
             f"{'step':>4}  {'action':<9} {'value':>9}  {'status':<8} {'goal mm':>9} "
             f"{'est. mm':>9} {'true mm':>9} {'error mm':>8} {'end s':>8}  fault"]

    def num(value: float | None, digits: int = 2) -> str:
        return "-" if value is None else f"{value:.{digits}f}"

    for s in report.steps:
        error = None if s.goal_mm is None or s.true_position_mm is None else \
            s.true_position_mm - s.goal_mm
        lines.append(f"{s.step:>4}  {s.action:<9} {s.value:>9g}  {s.status:<8} "
                     f"{num(s.goal_mm):>9} {num(s.position_mm):>9} "
                     f"{num(s.true_position_mm):>9} {num(error):>8} "
                     f"{num(s.ended_s, 2):>8}  {s.fault}")
    return "\n".join(lines)
