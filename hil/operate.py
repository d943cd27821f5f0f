"""The operator station's core, without any user interface: the console's host node
(:class:`OperatorHost`), the simulated robot it drives by default
(:class:`SimulatedRobot`), and the live view as text (:func:`status_text`,
:func:`map_strip`). ``hil.console`` puts them on a terminal (textual).

The console is one more host: it speaks the levels-not-edges request protocol of
:class:`hil.nodes.HostNode` (an ARM with the heartbeat's token only while the firmware
is IDLE, DISARM repeated), refuses what the firmware's state does not allow and says
why, and its go-to and back-out are one-step missions (:class:`hil.mission.MissionController`)
on the firmware's distance estimate. Losing the console stops the robot through the
firmware's host timeout; safety stays in the firmware.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace

import can

from dbc import Codec, Decoded, load_codec
from firmware_model import Firmware
from hil.buses import fresh_virtual_channel, open_node_bus
from hil.mission import Mission, MissionConfig, MissionController, MissionHost, Step
from hil.nodes import HostNode
from hil.runners.drivers import MonotonicClock, WallClockDriver, realtime_scheduling
from hil.runners.safestop import CycleEnd
from hil.runners.wallclock import SWITCH_INTERVAL_S, FreeRunningPlant, run_host
from hil.scenario import (
    Scenario,
    make_firmware,
    make_plant_node,
    network_and_entry,
    prepare_run,
)
from inpipe.errors import ConfigError
from sim_plant.network import Network

#: What each fault means and what the operator does about it (one line each).
FAULT_MEANINGS = {
    "NONE": "no fault",
    "OVERCURRENT": "motor current beyond its limit (jammed or overloaded)",
    "HOST_TIMEOUT": "no valid host command for the host timeout (the console stalled "
                    "or the link dropped)",
    "SENSOR_TIMEOUT": "the input-shaft encoder went silent",
    "SYNC_TIMEOUT": "the simulator's SIM_Sync stopped (lockstep only)",
    "BABBLING": "a node floods the bus",
    "E2E": "frames failed their end-to-end check (CRC, counter)",
    "BUS_ERROR": "the firmware's CAN interface refused to send (bus-off, queue full)",
    "STALE_DATA": "a frame a healthy bus cannot produce (a stuck counter or replay)",
    "SENSOR_MISMATCH": "the encoders disagree with the differential's speed law",
    "STUCK_SENSOR": "an encoder does not move while the motor drives",
    "OVERSPEED": "measured speed beyond the firmware's clamp",
    "REVERSE_MOTION": "the robot moves against the command (slipping back)",
    "SLIDING": "the robot moves while braked (it slides down the pipe)",
    "OVERRUN": "the firmware's own control loop stalled",
    "SECOND_SENDER": "a second host is sending commands",
    "SUPPLY_VOLTAGE": "supply voltage outside its range",
    "IMU_IMPLAUSIBLE": "IMU readings not physically possible",
    "SPRING_IMPLAUSIBLE": "spring compressions not physically possible",
    "ODOMETER_MISMATCH": "the odometer wheel disagrees with the tracks",
}
#: The way out of every latched fault, on screen beside it.
FAULT_WAY_OUT = "press c to clear the fault and re-arm (after fixing its cause)"
#: A speed key's step (mm/s).
SPEED_STEP_MM_S = 10.0


@dataclass(frozen=True)
class Telemetry:
    """One snapshot of what the console shows (the firmware's and the robot's frames)."""

    state: str | None
    fault: str | None
    target_mm_s: float
    commanded_mm_s: float | None
    measured_mm_s: float | None
    position_mm: float | None
    position_std_mm: float | None
    segment: int | None
    map_matched: bool
    slip: tuple[float, float, float] | None
    slip_valid: tuple[bool, bool, bool] | None
    current_a: float | None
    voltage_v: float | None
    frame_rates: dict[str, float]
    bad_frames: int
    rejected_by_firmware: int | None
    mode: str


class OperatorHost(MissionHost):
    """The console's host node: operator actions in (:meth:`submit`, from any thread),
    applied in the host's own command period; refusals and acknowledgements out as
    text lines (:attr:`messages`)."""

    EXTRA_FRAMES = (*MissionHost.EXTRA_FRAMES, "FW_Status", "FW_SlipEstimate")

    def __init__(self, bus: can.BusABC, codec: Codec, config: MissionConfig,
                 network: Network | None = None, max_speed_mm_s: float = 100.0) -> None:
        super().__init__(bus, codec, MissionController(Mission((), "console"), config))
        self.config = config
        self.network = network
        self.max_speed_mm_s = max_speed_mm_s
        self.messages: deque[str] = deque(maxlen=200)
        self._actions: deque[tuple[str, float]] = deque()
        self.manual_mm_s = 0.0
        self.direction = 1.0
        self.want_armed = False
        self.disarming = False
        self.clearing = False
        self.goto: MissionController | None = None
        self._driven = 0.0  # direction driven since the ARM (0: none)
        self._ack_said = True
        self._fault_said: str | None = None
        self.status: dict[str, float] = {}
        self.map_std_mm: float | None = None
        self.segment: int | None = None
        self.map_matched = False
        self.slip: tuple[float, float, float] | None = None
        self.slip_valid: tuple[bool, bool, bool] | None = None
        self.current_a: float | None = None
        self.voltage_v: float | None = None
        self.frame_counts: dict[int, int] = {}
        self.last_target_mm_s = 0.0
        self.frame_names = {m.frame_id: m.name for m in codec.messages}
        #: Wall time of the last DISARM key, and when the firmware was first seen out of
        #: ARMED/RUNNING after it (the acknowledgement on screen).
        self.disarm_key_s: float | None = None
        self.disarm_seen_s: float | None = None

    # -- the UI's side ----------------------------------------------------------------
    def submit(self, action: str, value: float = 0.0) -> None:
        """Queue an operator action: "arm", "disarm", "faster", "slower", "stop",
        "reverse", "clear", "goto" (value: mm), "back_out"."""
        if action == "disarm":
            self.disarm_key_s = time.monotonic()
            self.disarm_seen_s = None
        self._actions.append((action, value))

    def say(self, text: str) -> None:
        self.messages.append(text)

    # -- the host's period --------------------------------------------------------------
    def handle(self, msg: can.Message) -> None:
        self.frame_counts[msg.arbitration_id] = self.frame_counts.get(msg.arbitration_id,
                                                                      0) + 1
        super().handle(msg)

    def on_frame(self, d: Decoded) -> None:
        super().on_frame(d)
        s = d.signals
        if d.name == "FW_Status":
            self.status = {k: float(v) for k, v in s.items()}
        elif d.name == "FW_MapEstimate":
            self.map_std_mm = float(s["NetworkDistanceStd"])
            self.segment = int(s["Segment"])
            self.map_matched = int(s["MapMatched"]) == 1
        elif d.name == "FW_SlipEstimate":
            self.slip = (float(s["SlipA"]), float(s["SlipB"]), float(s["SlipC"]))
            self.slip_valid = (int(s["ValidA"]) == 1, int(s["ValidB"]) == 1,
                               int(s["ValidC"]) == 1)
        elif d.name == "PLANT_MotorEncoder":
            self.current_a = float(s["MotorCurrent"])
            self.voltage_v = float(s["SupplyVoltage"])

    def decide(self, now_s: float) -> tuple[str, float]:
        while self._actions:
            self._apply(*self._actions.popleft(), now_s)
        self._watch_state()
        request, target = self._command(now_s)
        self.last_target_mm_s = target
        return request, target

    def _command(self, now_s: float) -> tuple[str, float]:
        state = self.fw_state
        if self.disarming:
            return "DISARM", 0.0
        if self.clearing:
            if state == "FAULT":
                return "CLEAR", 0.0
            self.clearing = False
            self.say(f"fault cleared (state {state}); re-arming")
        if self.goto is not None:
            command = self.goto.command(now_s, self.view())
            if self.goto.finished:  # reached: hold at speed 0, armed (or aborted)
                self._say_goto(self.goto)
                self.want_armed = self.goto.aborted is None
                self.manual_mm_s, self._driven = 0.0, self.goto.direction
                self.goto = None
            return command.request, command.target_mm_s
        if not self.want_armed:
            return "NONE", 0.0
        target = self.direction * self.manual_mm_s
        if state == "IDLE":
            self._driven = 0.0
        if target != 0.0 and self._driven not in (0.0, math.copysign(1.0, target)):
            # the firmware judges motion against the run's direction since its ARM:
            # reverse through a stop in IDLE and a new ARM (hil.mission does the same)
            return ("DISARM" if state in ("ARMED", "RUNNING", "STOPPING") else "ARM"), 0.0
        if state in ("ARMED", "RUNNING") and target != 0.0:
            self._driven = math.copysign(1.0, target)
        return "ARM", target

    def _say_goto(self, goto: MissionController) -> None:
        (step, *_) = goto.report().steps
        where = "-" if step.position_mm is None else f"{step.position_mm:.1f} mm"
        if step.status == "reached":
            self.say(f"{goto.mission.steps[0].describe()}: reached at {where} (estimate); "
                     "holding at speed 0")
        else:
            self.say(f"{goto.mission.steps[0].describe()}: {step.status} ({step.fault}) at "
                     f"{where}")

    def _watch_state(self) -> None:
        state, fault = self.fw_state, self.fw_fault
        if fault not in (None, "NONE") and fault != self._fault_said:
            self._fault_said = fault
            self.manual_mm_s = 0.0  # a cleared fault re-arms standing, not driving
            self.say(f"FAULT {fault}: {FAULT_MEANINGS.get(fault, '?')}; {FAULT_WAY_OUT}")
        elif fault in (None, "NONE"):
            self._fault_said = None
        if not self._ack_said and state not in ("ARMED", "RUNNING"):
            self._ack_said = True
            self.disarm_seen_s = time.monotonic()
            self.say(f"DISARM acknowledged: the firmware is {state}")

    def _refuse(self, what: str, why: str) -> None:
        self.say(f"{what} refused: {why}")

    def _apply(self, action: str, value: float, now_s: float) -> None:
        state = self.fw_state
        if action == "disarm":
            self._disarm(now_s)
        elif action == "clear":
            self._clear()
        elif state == "FAULT" or state is None:
            self._refuse(action.upper().replace("_", " "),
                         "no heartbeat from the firmware yet" if state is None else
                         f"fault {self.fw_fault} latched: {FAULT_WAY_OUT}")
        elif action == "arm":
            self._arm()
        elif action in ("goto", "back_out"):
            self._start_goto(action, value)
        elif not self.want_armed or self.goto is not None:
            self._refuse(action.upper(), "not armed by the console (press a first)" if
                         self.goto is None else "a go-to is running (DISARM stops it)")
        else:
            self._speed(action)

    def _disarm(self, now_s: float) -> None:
        if self.goto is not None:
            self.goto.abort("DISARM", now_s)
            self.goto = None
        self.disarming, self.want_armed, self.clearing = True, False, False
        self.manual_mm_s = 0.0
        self._ack_said = False
        self.say("DISARM sent (repeated until the firmware stops)")

    def _clear(self) -> None:
        if self.fw_state != "FAULT":
            self._refuse("CLEAR", f"no fault latched (state {self.fw_state or 'unknown'})")
            return
        self.clearing, self.disarming, self.want_armed = True, False, True
        self.say("CLEAR sent; the console re-arms once the firmware is IDLE")

    def _arm(self) -> None:
        if self.fw_state != "IDLE":
            self._refuse("ARM", f"the firmware is {self.fw_state} (ARM needs IDLE)")
        elif not self.robot_seen or self.arm_token is None:
            self._refuse("ARM", "no robot sensor frames or ARM token seen yet")
        else:
            self.want_armed, self.disarming = True, False
            self.say("ARM sent (the firmware holds still for its calibration, then "
                     "drives)")

    def _speed(self, action: str) -> None:
        if action == "faster":
            self.manual_mm_s = min(self.max_speed_mm_s, self.manual_mm_s + SPEED_STEP_MM_S)
        elif action == "slower":
            self.manual_mm_s = max(0.0, self.manual_mm_s - SPEED_STEP_MM_S)
        elif action == "stop":
            self.manual_mm_s = 0.0
        elif action == "reverse":
            self.direction = -self.direction
        self.say(f"speed {self.direction * self.manual_mm_s:+.0f} mm/s"
                 + (" (reversing: the firmware stops and re-arms first)" if
                    self._driven not in (0.0, self.direction) and self.manual_mm_s else ""))

    def _start_goto(self, action: str, value: float) -> None:
        step = Step("goto", value) if action == "goto" else Step("back_out")
        mission = Mission((step,), "console")
        if self.network is not None:
            half = self.config.entry_mm
            try:
                mission.check_range(half, self.network.length_mm - half)
            except ConfigError as err:
                self._refuse(step.describe(), str(err))
                return
        active = self.fw_state in ("ARMED", "RUNNING", "STOPPING")
        self.goto = MissionController(mission, self.config,
                                      direction=self._driven if active else 0.0)
        self.want_armed, self.disarming = True, False
        self.say(f"{step.describe()} started")

    def telemetry(self) -> Telemetry:
        mode = "go-to" if self.goto is not None else (
            "DISARM" if self.disarming else "CLEAR" if self.clearing else
            "armed" if self.want_armed else "standby")
        return Telemetry(
            state=self.fw_state, fault=self.fw_fault,
            target_mm_s=self.last_target_mm_s,
            commanded_mm_s=self.status.get("TargetSpeed"),
            measured_mm_s=self.status.get("MeasuredSpeed"),
            position_mm=self.position_mm, position_std_mm=self.map_std_mm,
            segment=self.segment, map_matched=self.map_matched,
            slip=self.slip, slip_valid=self.slip_valid,
            current_a=self.current_a, voltage_v=self.voltage_v,
            frame_rates={}, bad_frames=self.bad_frames,
            rejected_by_firmware=None if "RejectedFrames" not in self.status else
            int(self.status["RejectedFrames"]),
            mode=mode)


class FrameRates:
    """Frames per second of each message the console receives, over the last window."""

    def __init__(self, host: OperatorHost, window_s: float = 1.0) -> None:
        self.host = host
        self.window_s = window_s
        self._last: tuple[float, dict[int, int]] | None = None
        self.rates: dict[str, float] = {}

    def update(self, now_s: float) -> dict[str, float]:
        counts = dict(self.host.frame_counts)
        if self._last is None:
            self._last = (now_s, counts)
        elif now_s - self._last[0] >= self.window_s:
            t0, before = self._last
            span = now_s - t0
            names = self.host.frame_names
            self.rates = {names.get(i, f"0x{i:03X}"): (n - before.get(i, 0)) / span
                          for i, n in sorted(counts.items())}
            self._last = (now_s, counts)
        return self.rates


def map_strip(network: Network, position_mm: float | None, std_mm: float | None,
              width: int = 60) -> str:
    """The network as one line of ``width`` characters (``=`` straights, ``~`` bends,
    ``|`` between segments), the estimated position ``@`` with its one-sigma ``<>``."""
    total = network.length_mm
    cells = []
    for i in range(width):
        s = (i + 0.5) / width * total
        seg = network.segments[network.segment_index(s)]
        cells.append("~" if seg.radius_mm is not None else "=")
    for seg in network.segments[1:]:
        i = min(width - 1, int(seg.s_start_mm / total * width))
        cells[i] = "|"
    if position_mm is not None and math.isfinite(position_mm):
        at = min(width - 1, max(0, int(position_mm / total * width)))
        if std_mm is not None and std_mm > 0.0:
            lo = max(0, int((position_mm - std_mm) / total * width))
            hi = min(width - 1, int((position_mm + std_mm) / total * width))
            if lo < at:
                cells[lo] = "<"
            if hi > at:
                cells[hi] = ">"
        cells[at] = "@"
    return "".join(cells)


def _num(value: float | None, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def status_text(t: Telemetry, network: Network | None, width: int = 60) -> str:
    """The live view as plain text lines."""
    fault = t.fault or "NONE"
    lines = [
        f"state {t.state or '(no heartbeat)'}   fault {fault}   console {t.mode}",
    ]
    if fault != "NONE":
        lines.append(f"  {fault}: {FAULT_MEANINGS.get(fault, '?')}")
        lines.append(f"  way out: {FAULT_WAY_OUT}")
    lines += [
        f"speed: console {t.target_mm_s:+7.2f}  firmware target "
        f"{_num(t.commanded_mm_s, '+7.2f')}  measured {_num(t.measured_mm_s, '+7.2f')} mm/s",
        f"distance {_num(t.position_mm, '8.1f')} mm  +- {_num(t.position_std_mm, '.1f')} mm"
        f"  segment {_num(t.segment, 'd')}"
        + ("" if network is None or t.segment is None or
           not 0 <= t.segment < len(network.segments)
           else f" ({network.segments[t.segment].name})")
        + ("  map matched" if t.map_matched else ""),
    ]
    if network is not None:
        lines.append("[" + map_strip(network, t.position_mm, t.position_std_mm, width) + "]")
    if t.slip is not None and t.slip_valid is not None:
        lines.append("slip " + "  ".join(
            f"{track} {value * 100:+6.2f} %{'' if ok else ' (invalid)'}"
            for track, value, ok in zip("ABC", t.slip, t.slip_valid, strict=True)))
    lines.append(f"motor {_num(t.current_a, '.3f')} A   supply {_num(t.voltage_v, '.1f')} V")
    rates = t.frame_rates
    busiest = sorted(rates.items(), key=lambda kv: -kv[1])[:4]
    lines.append(f"bus {sum(rates.values()):.0f} frames/s ("
                 + ", ".join(f"{n} {r:.0f}" for n, r in busiest)
                 + f")  E2E/decode errors {t.bad_frames}  firmware rejected "
                 f"{_num(t.rejected_by_firmware, 'd')}")
    return "\n".join(lines)


class SimulatedRobot:
    """The plant and the firmware on the wall clock, each on its own thread, on a fresh
    python-can virtual channel: what ``inpipe operate`` drives by default. It runs until
    :meth:`stop` (no end at the network's end, no safe-stop end: the operator decides)."""

    def __init__(self, scenario: Scenario, codec: Codec | None = None) -> None:
        self.setup = prepare_run(scenario, codec, None)
        self.codec = self.setup.codec
        self.channel = fresh_virtual_channel()
        self._buses = [open_node_bus(node, self.codec, "virtual", self.channel,
                                     receive_own_messages=False, preserve_timestamps=False)
                       for node in ("PLANT", "FW")]
        plant_bus, fw_bus = self._buses
        self.clock = MonotonicClock()
        self.node = make_plant_node(self.setup, scenario, plant_bus)
        self.firmware: Firmware = make_firmware(scenario, self.setup.params,
                                                self.setup.network, self.codec, fw_bus)
        self.driver = WallClockDriver(self.firmware, fw_bus, clock=self.clock)
        self.free = FreeRunningPlant(self.node, self.clock,
                                     power_stage_timeout_s=self.setup.params.
                                     power_stage_timeout_s)
        self._done = threading.Event()
        self._threads: list[threading.Thread] = []
        self._switch: float | None = None

    @property
    def entry_mm(self) -> float:
        return self.setup.plant.start_mm

    def start(self) -> None:
        """Start the firmware's and the plant's threads (real-time scheduling where the
        machine grants it, and the short GIL switch interval of the wall-clock runs)."""
        never = _NeverEnds()
        ends = CycleEnd(self.setup.plant, self.setup.limits.travel_mm, None, mission=never)
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(SWITCH_INTERVAL_S)
        self._threads = [
            _realtime_thread("firmware", lambda: self.driver.run(self._done.is_set)),
            _realtime_thread("plant", lambda: self.free.run(ends, lambda now: False, 2**62,
                                                            stop=self._done.is_set)),
        ]
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        self._done.set()
        for t in self._threads:
            t.join(timeout=5.0)
        if self._switch is not None:
            sys.setswitchinterval(self._switch)
        for bus in self._buses:
            bus.shutdown()
        self.setup.recorder.close()


def _realtime_thread(name: str, body: Callable[[], object]) -> threading.Thread:
    def run() -> None:
        realtime_scheduling()
        body()
    return threading.Thread(target=run, name=name, daemon=True)


class _NeverEnds:
    """A run end that never comes (the console's robot runs until it is stopped)."""

    finished = False
    aborted: str | None = None


class HostLoop:
    """The console's host node on its own thread and command period."""

    def __init__(self, host: HostNode, bus: can.BusABC) -> None:
        self.host = host
        self.bus = bus
        self._done = threading.Event()
        self.clock = MonotonicClock()
        self._thread = _realtime_thread("host", self._run)

    def _run(self) -> None:
        run_host(self.host, self.bus, self.clock, self.clock.now(),
                 lambda: self._done.is_set() or self.host.done)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._done.set()
        self._thread.join(timeout=5.0)


@dataclass
class ConsoleParts:
    """What the console drives: its host on a bus, the network for the map strip, and
    the simulated robot (None on another bus) it started."""

    host: OperatorHost
    bus: can.BusABC
    network: Network | None
    robot: SimulatedRobot | None = None


def open_console(scenario: Scenario, interface: str | None = None,
                 channel: str | None = None, bitrate: int | None = None,
                 codec: Codec | None = None) -> ConsoleParts:
    """The console's parts: with no ``interface``, a simulated robot (the scenario's,
    on the wall clock) on a fresh virtual channel; else the host alone on that bus
    (python-can's configuration fills what is not given)."""
    codec = codec or load_codec()
    network, entry = network_and_entry(scenario)
    robot = None
    if interface is None:
        robot = SimulatedRobot(replace(scenario, clock="wall"), codec)
        interface, channel = "virtual", robot.channel
    kwargs = {"preserve_timestamps": False} if interface == "virtual" else {}
    bus = open_node_bus("HOST", codec, interface, channel, bitrate,
                        receive_own_messages=False, **kwargs)
    config = MissionConfig(entry_mm=entry, cruise_mm_s=scenario.target, hold_at_end=True)
    return ConsoleParts(OperatorHost(bus, codec, config, network), bus, network, robot)
