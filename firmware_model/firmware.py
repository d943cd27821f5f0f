"""The motor-driver firmware: state machine, input-shaft speed control, watchdogs.

It sends frames through a :class:`BusPort` and is given time as an argument: a driver
(``hil.runners.drivers``) hands it every received frame with the time it arrived
(:meth:`Firmware.handle`) and runs the control step (:meth:`Firmware.step`) once per
control period, on SIM_Sync in lockstep or on its own deadlines on the wall clock. The
firmware knows nothing of either: a step uses everything handled before it.

States (numbers from the DBC's value table)::

    BOOT -> IDLE --ARM + token--> ARMED --target != 0 (after the calibration hold)--> RUNNING
    RUNNING --DISARM--> STOPPING -> IDLE
    any active state --fault--> STOPPING (fault latched) -> FAULT --CLEAR--> IDLE

A protected frame is used only when it is fresh (``dbc.counter.FreshnessCheck``: its
alive counter judged against the time since the last one) and its content is plausible
(an ARM carries the token on offer; an encoder sample does not jump further than the
robot can accelerate, ``firmware_model.plausibility``). A frame a healthy bus cannot
produce (stale) latches STALE_DATA. Operator requests are levels: the host repeats
DISARM until the heartbeat acknowledges it, so a lost frame does not lose a DISARM.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import numpy as np

from dbc import Codec, Decoded, E2EState, load_codec
from dbc.codec import COUNTER_MODULO
from dbc.counter import FreshnessCheck, Verdict
from firmware_model.config import FirmwareConfig
from firmware_model.encoder import Encoder
from firmware_model.estimator import ESTIMATOR_INPUTS, Estimate, EstimatorFrontEnd
from firmware_model.plausibility import STUCK, Plausibility
from firmware_model.ports import BusPort
from firmware_model.safety import SafetyMonitor, SenderCheck
from inpipe.errors import FrameError


class State(enum.Enum):
    BOOT = "BOOT"
    IDLE = "IDLE"
    ARMED = "ARMED"
    RUNNING = "RUNNING"
    STOPPING = "STOPPING"
    FAULT = "FAULT"


class Fault(enum.Enum):
    NONE = "NONE"
    OVERCURRENT = "OVERCURRENT"
    HOST_TIMEOUT = "HOST_TIMEOUT"
    SENSOR_TIMEOUT = "SENSOR_TIMEOUT"
    SYNC_TIMEOUT = "SYNC_TIMEOUT"
    BABBLING = "BABBLING"
    E2E = "E2E"
    BUS_ERROR = "BUS_ERROR"
    STALE_DATA = "STALE_DATA"
    SENSOR_MISMATCH = "SENSOR_MISMATCH"
    STUCK_SENSOR = "STUCK_SENSOR"
    OVERSPEED = "OVERSPEED"
    REVERSE_MOTION = "REVERSE_MOTION"
    SLIDING = "SLIDING"
    OVERRUN = "OVERRUN"
    SECOND_SENDER = "SECOND_SENDER"
    SUPPLY_VOLTAGE = "SUPPLY_VOLTAGE"
    IMU_IMPLAUSIBLE = "IMU_IMPLAUSIBLE"
    SPRING_IMPLAUSIBLE = "SPRING_IMPLAUSIBLE"
    ODOMETER_MISMATCH = "ODOMETER_MISMATCH"


class Request(enum.Enum):
    NONE = "NONE"
    ARM = "ARM"
    DISARM = "DISARM"
    CLEAR = "CLEAR"


_ACTIVE = (State.ARMED, State.RUNNING, State.STOPPING)
#: Faults that brake at once instead of ramping down under speed control: the speed
#: measurement is wrong, missing or not to be believed (stale or forged frames, a second
#: sender), the motor is overloaded, the robot is losing its grip (a module's contact not
#: as the pipe gives it, the body outrunning its tracks: docs/value-plausibility.md), or
#: the firmware's own loop stalled past the power stage's timeout (docs/stalls.md).
BRAKE_AT_ONCE = frozenset({Fault.SENSOR_MISMATCH, Fault.STUCK_SENSOR, Fault.OVERSPEED,
                           Fault.REVERSE_MOTION, Fault.SLIDING, Fault.OVERCURRENT,
                           Fault.SENSOR_TIMEOUT, Fault.STALE_DATA, Fault.OVERRUN,
                           Fault.SECOND_SENDER, Fault.SPRING_IMPLAUSIBLE,
                           Fault.ODOMETER_MISMATCH})
#: Float slack of the timeout comparisons: a gap of exactly the timeout is not beyond it.
_TIME_EPS_S = 1e-9
#: Longest gap between two encoder samples the PI integrates over (lost frames).
_MAX_STEP_PERIODS = 5
#: A controlled stop keeps speed control only while the last accepted input-shaft sample
#: is at most this many control periods old; beyond, it brakes open-loop.
_TRUSTED_SHAFT_PERIODS = 3


@dataclass
class Counters:
    """Frame accounting; ``rejected_*`` frames were never used."""

    received: int = 0
    rejected_decode: int = 0  # unknown ID, bad length, bad CRC, CAN FD
    rejected_counter: int = 0  # duplicate, late or reordered (alive counter)
    rejected_stale: int = 0  # stale: a counter or content a healthy bus cannot produce
    rejected_range: int = 0  # a value outside its DBC range or choice table
    ignored: int = 0  # valid frames not meant for the firmware
    clamped_commands: int = 0
    send_errors: int = 0  # frames the interface refused to send (bus-off, queue full)
    #: Frames that had queued before the driver's loop started (never handled).
    backlog: int = 0

    @property
    def rejected(self) -> int:
        return self.rejected_decode + self.rejected_counter + self.rejected_stale + \
            self.rejected_range


@dataclass
class FaultRecord:
    """The fault memory's entry of one fault kind: when it was first and last seen
    (firmware time), how often, and whether it was ever the cause the firmware
    latched (the first fault after a CLEAR)."""

    fault: Fault
    first_s: float
    last_s: float
    count: int = 1
    latched: bool = False


@dataclass
class _Inputs:
    """Latest sensor values, with the firmware time they arrived."""

    shaft_total: int | None = None
    shaft_time: float = -math.inf
    sprocket_totals: tuple[int, int, int] | None = None
    motor_current_a: float = 0.0
    host_time: float = -math.inf
    host_target_mm_s: float = 0.0
    requests: list[Request] = field(default_factory=list)
    span_s: float = 0.0  # time the frame being handled covers (its counter step)


class Firmware:
    """Firmware model: ``handle(msg, now)`` for each received frame, ``step(now)`` once per
    control period; times in seconds of the driver's clock."""

    def __init__(
        self,
        bus: BusPort,
        config: FirmwareConfig,
        codec: Codec | None = None,
    ) -> None:
        self.bus = bus
        self.config = config
        self.codec = codec or load_codec()
        self.e2e = E2EState()
        self.counters = Counters()
        self.state = State.BOOT
        self.fault = Fault.NONE
        self.clamped = False
        #: Firmware time of the frame or step handled last.
        self.now = 0.0
        #: The cycle number the last motor command carried (FW_MotorCommand.SyncCycle).
        self.cycle = 0
        self.steps = 0
        #: Every fault kind seen, in the order first seen (one entry per kind).
        self.fault_memory: dict[Fault, FaultRecord] = {}
        #: The cause latched first since boot (kept across CLEARs; None: none yet).
        self.first_fault: Fault | None = None
        #: Firmware time of the last control step, and the longest gap between two.
        self._last_step_s: float | None = None
        self.worst_step_gap_s = 0.0
        #: Steps whose gap from the one before exceeded ``max_step_gap_s`` (stalls).
        self.stalls = 0
        period = config.control_period_s
        self._init_controller()
        self._in = _Inputs()
        self._fresh = FreshnessCheck()
        self._cycle_s = {m.name: m.cycle_time_s or period for m in self.codec.messages}
        self._init_arming()
        self.plausibility = Plausibility(config.calibration, config.plausibility,
                                         config.max_speed_mm_s, period, config.estimator)
        self._driving = False  # the motor command last sent was DRIVE
        self._init_from_dbc(period)
        self._init_handlers()
        self._init_bus_checks(period)

    def _init_controller(self) -> None:
        """The speed reference and the PI on the input shaft's speed."""
        self.speed_ref_mm_s = 0.0
        self.duty = 0.0
        self._integral_rad = 0.0
        self._last_shaft_total: int | None = None
        self._last_shaft_step_time = 0.0
        self._w_meas = 0.0  # input-shaft speed from the last two encoder samples
        #: Encoder periods since the sample the PI last used, from the alive counters
        #: (several when frames were lost); 0: no new sample.
        self._shaft_periods = 0
        self._shaft_counter: int | None = None

    def _init_arming(self) -> None:
        """ARM tokens (FW_Heartbeat.ArmToken): drawn from a generator seeded with
        ``config.arm_token_seed`` (on the robot: a hardware random source at boot), a
        new one after every accepted ARM."""
        self._rng = np.random.default_rng([self.config.arm_token_seed, 0x41524D])
        self.arm_token = self._new_token()
        self._used_token: int | None = None
        self.acknowledged = Request.NONE

    def _init_handlers(self) -> None:
        """The frame handlers, and the estimator fed every accepted frame it reads."""
        config = self.config
        self._handlers: dict[str, Callable[[Decoded], None]] = {
            "HOST_Command": self._on_host_command,
            "PLANT_MotorEncoder": self._on_motor_encoder,
            "PLANT_TrackEncoders": self._on_track_encoders,
            "PLANT_Odometer": self._on_odometer,
            "PLANT_ImuAccel": self._on_accel,
            "PLANT_ImuGyro": self._on_gyro,
            "PLANT_Springs": self._on_springs,
        }
        self._last_sprocket_totals: tuple[int, int, int] | None = None
        self.measured_speed_mm_s = 0.0
        #: Slip/odometry estimator: fed every accepted frame, stepped each control period.
        self.estimator = (None if config.estimator is None
                          else EstimatorFrontEnd(config.estimator, self.codec,
                                                 config.control_period_s))
        self.estimate: Estimate | None = None
        #: Firmware time of the last ARM (start of the standstill calibration hold).
        self._armed_s = -math.inf
        if self.estimator is not None:
            for name in ESTIMATOR_INPUTS:
                self._handlers.setdefault(name, self.estimator.on_frame)

    def _init_bus_checks(self, period: float) -> None:
        """Bus-level checks, and the hooks that see each frame's verdict."""
        #: Bus-level checks (babbling, error frames).
        self.safety = SafetyMonitor(expected_frames_per_period=sum(
            period / m.cycle_time_s for m in self.codec.messages
            if "FW" not in m.senders and m.cycle_time_s))  # event frames: not periodic
        #: Why the last stale frame was refused (for logs and tests).
        self.last_stale: str | None = None
        #: Two senders of one message (SECOND_SENDER), and why it was latched.
        self.senders = SenderCheck()
        self.second_sender: str | None = None
        #: Called with every frame that passed all checks and is about to be used ...
        self.on_accept: Callable[[can.Message], None] | None = None
        #: ... and with every frame meant for the firmware that a check refused.
        self.on_reject: Callable[[can.Message], None] | None = None

    def _init_from_dbc(self, period: float) -> None:
        """The encoders' wraps, the value tables and the send periods, from the DBC."""
        codec = self.codec
        self._odometer = Encoder(codec.wrap_modulus("PLANT_Odometer", "OdometerCount"))
        self._shaft = Encoder(codec.wrap_modulus("PLANT_MotorEncoder", "ShaftCount"))
        modulus = codec.wrap_modulus("PLANT_TrackEncoders", "CountA")
        self._sprockets = (Encoder(modulus), Encoder(modulus), Encoder(modulus))
        self._state_code = {v: k for k, v in codec.choices("FW_Heartbeat", "State").items()}
        self._fault_code = {v: k for k, v in codec.choices("FW_Heartbeat", "Fault").items()}
        self._request_of = {k: Request(v) for k, v in
                            codec.choices("HOST_Command", "Request").items()}
        self._ack_code = {v: k for k, v in codec.choices("FW_Heartbeat",
                                                         "AckRequest").items()}
        self._every = {
            name: max(1, round((codec.info(name).cycle_time_s or period) / period))
            for name in ("FW_Heartbeat", "FW_Status")
        }

    @property
    def fault_latched(self) -> bool:
        return self.fault is not Fault.NONE

    @property
    def last_host_command_s(self) -> float:
        """Firmware time of the last accepted host command (-inf: none yet)."""
        return self._in.host_time

    # -- receiving ---------------------------------------------------------------------
    def handle(self, msg: can.Message, now: float) -> None:
        """Handle one frame received at firmware time ``now`` (decode, end-to-end and
        freshness checks, dispatch). Frames not meant for the firmware are counted as
        bus traffic (babbling) and ignored."""
        self.now = now
        self.counters.received += 1
        self._check_stalled(now)
        self.safety.on_frame()
        if msg.is_error_frame:
            self.counters.rejected_decode += 1
            self._rejected(msg)
            if self.safety.on_error_frame(msg, now):
                self.latch_fault(Fault.BUS_ERROR)
            return
        try:
            decoded = self.codec.decode(msg)
        except FrameError:
            self.counters.rejected_decode += 1
            self._rejected(msg)
            return
        handler = self._handlers.get(decoded.name)
        if handler is None:
            self.counters.ignored += 1
            return
        if self.codec.out_of_range(decoded) is not None:
            self.counters.rejected_range += 1
            self._rejected(msg)
            return
        if decoded.counter is not None and not self._fresh_and_plausible(msg, decoded):
            self._rejected(msg)
            return
        if self.on_accept is not None:
            self.on_accept(msg)
        handler(decoded)
        if self.estimator is not None and handler != self.estimator.on_frame:
            self.estimator.on_frame(decoded)

    def refuse(self, msg: can.Message) -> None:
        """A frame its driver refused on the firmware's behalf (a lockstep SYNC that
        failed its plausibility check): counted as rejected (FW_Status.RejectedFrames)."""
        self.counters.rejected_decode += 1
        self._rejected(msg)

    def _rejected(self, msg: can.Message) -> None:
        if self.on_reject is not None:
            self.on_reject(msg)

    def _fresh_and_plausible(self, msg: can.Message, d: Decoded) -> bool:
        """Freshness (alive counter against time) and content (physics, ARM token) of a
        protected frame; commits it as its message's reference when both hold."""
        assert d.counter is not None
        now, payload = self.now, bytes(msg.data)
        verdict = self._fresh.check(d.name, d.counter, payload, now, self._cycle_s[d.name])
        second = self.senders.on_frame(d.name, now, self._cycle_s[d.name],
                                       verdict is Verdict.LATE)
        if second is not None:
            self.second_sender = self.second_sender or second
            self.counters.rejected_stale += 1
            self.latch_fault(Fault.SECOND_SENDER)
            return False
        if verdict is Verdict.FRESH:
            self._in.span_s = self._fresh.span_cycles * self._cycle_s[d.name]
            problem = self._implausible(d)
            if problem is None:
                self._fresh.commit(d.name, d.counter, payload, now)
                return True
            if problem.endswith(STUCK):
                self.counters.rejected_stale += 1
                self.last_stale = problem
                self.latch_fault(Fault.STUCK_SENSOR)
                return False
            verdict = Verdict.STALE
        else:
            problem = f"{d.name}: {verdict.value} alive counter {d.counter}"
        if verdict.evidence:
            self.counters.rejected_stale += 1
            self.last_stale = problem
            self.latch_fault(Fault.STALE_DATA)
        else:
            self.counters.rejected_counter += 1
        return False

    def _implausible(self, d: Decoded) -> str | None:
        """Why the content of a fresh-looking frame cannot be true (None: it can)."""
        span, plaus, sig = self._in.span_s, self.plausibility, d.signals
        plaus.braking = not self._driving
        if d.name == "HOST_Command":
            request = self._request_of.get(int(sig["Request"]), Request.NONE)
            token = int(sig.get("ArmToken", 0))
            if request is Request.ARM and token != self.arm_token and not (
                    token == self._used_token and self.state in (State.ARMED, State.RUNNING)):
                return f"HOST_Command: ARM with token {token}, {self.arm_token} on offer"
        elif d.name == "PLANT_MotorEncoder":
            return plaus.shaft_problem(self._shaft.peek(int(sig["ShaftCount"])), span)
        elif d.name == "PLANT_TrackEncoders":
            totals = tuple(e.peek(int(sig[f"Count{t}"]))
                           for e, t in zip(self._sprockets, "ABC", strict=True))
            return plaus.tracks_problem((totals[0], totals[1], totals[2]), span)
        elif d.name == "PLANT_Odometer":
            return plaus.odometer_problem(self._odometer.peek(int(sig["OdometerCount"])),
                                          span)
        return None

    def _new_token(self) -> int:
        return int(self._rng.integers(1, 256))

    def _on_host_command(self, d: Decoded) -> None:
        self._in.host_time = self.now
        target = float(d.signals["TargetSpeed"])
        limit = self.config.max_speed_mm_s
        self.clamped = abs(target) > limit
        if self.clamped:
            self.counters.clamped_commands += 1
            target = math.copysign(limit, target)
        self._in.host_target_mm_s = target
        request = self._request_of.get(int(d.signals["Request"]), Request.NONE)
        if request is Request.ARM and int(d.signals.get("ArmToken", 0)) != self.arm_token:
            return  # a repeat of the ARM already honoured (token used): nothing to do
        if request is not Request.NONE:
            self._in.requests.append(request)

    def brake_now(self, fault: Fault) -> None:
        """The driver lost the firmware's time source (in lockstep: SIM_Sync stopped):
        latch ``fault`` and, when active, brake at once with a BRAKE motor command sent
        now (there is no time left to ramp in)."""
        if self.state not in _ACTIVE:
            return
        self.latch_fault(fault)
        self._brake_open_loop()
        self._send_brake()

    def _send_brake(self) -> None:
        """A BRAKE motor command now."""
        self._send(self.codec.message("FW_MotorCommand", {
            "Mode": 0, "Duty": 0.0, "SyncCycle": self.cycle}, self.e2e))

    def brake_for_exit(self) -> bool:
        """The node is being shut down (SIGINT/SIGTERM): when active, the BRAKE motor
        command of :meth:`brake_now` now, latching nothing (no fault was seen), and IDLE
        (driving again needs a fresh ARM). Returns whether it was active."""
        if self.state not in _ACTIVE:
            return False
        self._brake_open_loop()
        self.state = State.IDLE
        self._send_brake()
        return True

    def _on_motor_encoder(self, d: Decoded) -> None:
        self._in.shaft_total = self._shaft.update(int(d.signals["ShaftCount"]))
        self._in.shaft_time = self.now
        last, self._shaft_counter = self._shaft_counter, d.counter
        self._shaft_periods += 1 if last is None or d.counter is None else \
            (d.counter - last) % COUNTER_MODULO
        self._in.motor_current_a = float(d.signals["MotorCurrent"])
        self.plausibility.on_shaft(self._in.shaft_total, self._in.span_s,
                                   self._in.motor_current_a, self.now)
        self._latch_implausible(self.plausibility.on_supply(
            float(d.signals["SupplyVoltage"]), self._in.span_s))

    def _on_track_encoders(self, d: Decoded) -> None:
        self._in.sprocket_totals = (
            self._sprockets[0].update(int(d.signals["CountA"])),
            self._sprockets[1].update(int(d.signals["CountB"])),
            self._sprockets[2].update(int(d.signals["CountC"])),
        )
        self.plausibility.on_tracks(self._in.sprocket_totals, self._in.span_s, self.now)

    def _on_odometer(self, d: Decoded) -> None:
        self.plausibility.on_odometer(self._odometer.update(int(d.signals["OdometerCount"])),
                                      self._in.span_s)
        self._latch_implausible(self.plausibility.odometer_mismatch(self.now, self.estimate))

    def _on_accel(self, d: Decoded) -> None:
        sig = d.signals
        self._latch_implausible(self.plausibility.on_accel(
            float(sig["AccelX"]), float(sig["AccelY"]), float(sig["AccelZ"])))

    def _on_gyro(self, d: Decoded) -> None:
        sig = d.signals
        self._latch_implausible(self.plausibility.on_gyro(
            float(sig["GyroX"]), float(sig["GyroY"]), float(sig["GyroZ"]), self.estimate,
            self.now))

    def _on_springs(self, d: Decoded) -> None:
        sig = d.signals
        self._latch_implausible(self.plausibility.on_springs(
            (float(sig["CompressionA"]), float(sig["CompressionB"]),
             float(sig["CompressionC"])), self.estimate))

    def _latch_implausible(self, fault: str | None) -> None:
        """Latch the fault a value check named (None: the value is plausible)."""
        if fault is not None:
            self.latch_fault(Fault[fault])

    # -- control step ------------------------------------------------------------------
    def latch_fault(self, fault: Fault) -> None:
        """Latch ``fault`` until an explicit CLEAR and stop: a controlled stop (the
        reference ramps down under speed control), or, for a fault that says the speed
        measurement or the grip cannot be trusted (``BRAKE_AT_ONCE``), the brake at once
        (the self-locking worm holds the robot). A latched fault keeps its first cause:
        later ones go to the fault memory only."""
        if fault is Fault.NONE:
            raise ValueError("latch_fault: NONE is no fault")
        first = self.fault is Fault.NONE
        if first:
            self.fault = fault
            self.first_fault = self.first_fault or fault
        record = self.fault_memory.get(fault)
        if record is None:
            self.fault_memory[fault] = FaultRecord(fault, self.now, self.now, latched=first)
        else:
            record.last_s = self.now
            record.count += 1
            record.latched = record.latched or first
        if fault in BRAKE_AT_ONCE and self.state in _ACTIVE:
            self._brake_open_loop()
        elif self.state in (State.ARMED, State.RUNNING):
            self.state = State.STOPPING
        elif self.state in (State.BOOT, State.IDLE):
            self.state = State.FAULT

    def _brake_open_loop(self) -> None:
        """To FAULT with the brake applied now, whatever the speed loop would do."""
        self.state = State.FAULT
        self.speed_ref_mm_s = 0.0
        self._integral_rad = 0.0
        self.duty = 0.0

    def step(self, now: float, cycle: int | None = None) -> None:
        """One control period at firmware time ``now``: watchdogs, state machine, speed
        control, frames out. ``cycle`` is the number the motor command carries
        (FW_MotorCommand.SyncCycle: the SYNC's cycle in lockstep); None: the firmware's
        own step count."""
        cfg = self.config
        self.now = now
        self.cycle = self.steps if cycle is None else cycle
        dt = cfg.control_period_s
        if self.state is State.BOOT:
            self.state = State.IDLE
        self._check_own_timing(now)
        self._apply_requests()
        self._watchdogs(now)
        if self.state is State.ARMED and self._in.host_target_mm_s != 0.0 and \
                not self.calibrating(now):
            self.state = State.RUNNING
        self._ramp_reference(dt)
        self._control(dt)
        self._measure_track_speed(dt)
        if self.estimator is not None:
            self.estimate = self.estimator.step(now)
        self._send_outputs()
        self.steps += 1

    def _check_own_timing(self, now: float) -> None:
        """The firmware's own stall: steps further apart than ``max_step_gap_s`` (a
        stopped or starved process, a skipped control task) mean the power stage may
        have braked on a silent command stream; while active that is OVERRUN, braked at
        once, latched first (before the watchdogs blame the host or the sensors for the
        silence the stall made)."""
        last, self._last_step_s = self._last_step_s, now
        if last is None:
            return
        gap = now - last
        self.worst_step_gap_s = max(self.worst_step_gap_s, gap)
        if gap > self.config.max_step_gap_s + _TIME_EPS_S:
            self.stalls += 1
            if self.state in _ACTIVE:
                self.latch_fault(Fault.OVERRUN)

    def _check_stalled(self, now: float) -> None:
        """A frame received while the control step is overdue beyond ``max_step_gap_s``
        (the control task starved while frames still come in): OVERRUN, before the frame
        is judged; what the sensors show now (the power stage's brake) is the stall's
        effect, not their fault."""
        last = self._last_step_s
        if last is not None and self.state in _ACTIVE and \
                now - last > self.config.max_step_gap_s + _TIME_EPS_S:
            self.latch_fault(Fault.OVERRUN)

    def _watchdogs(self, now: float) -> None:
        """Babbling, the physics checks and the host and sensor timeouts of this period."""
        cfg = self.config
        if self.safety.end_period():
            self.latch_fault(Fault.BABBLING)
        direction = math.copysign(1.0, self._in.host_target_mm_s) \
            if self._in.host_target_mm_s != 0.0 else 0.0
        implausible = self.plausibility.step(now, self._driving, direction, self.duty)
        if implausible is not None:
            self.latch_fault(Fault[implausible])
        if self.state in _ACTIVE:
            if now - self._in.host_time > cfg.host_timeout_s + _TIME_EPS_S:
                self.latch_fault(Fault.HOST_TIMEOUT)
            if now - self._in.shaft_time > cfg.sensor_timeout_s + _TIME_EPS_S:
                self.latch_fault(Fault.SENSOR_TIMEOUT)

    def _ramp_reference(self, dt: float) -> None:
        """The speed reference towards the host's target (RUNNING) or to a stop, within
        the ramp limits; a stop that reaches standstill ends in IDLE (or FAULT)."""
        cfg = self.config
        if self.state is State.RUNNING:
            target = self._in.host_target_mm_s
            step = cfg.accel_limit_mm_s2 * dt
        else:
            target = 0.0
            step = cfg.stop_decel_mm_s2 * dt
        self.speed_ref_mm_s += max(-step, min(step, target - self.speed_ref_mm_s))
        if self.state is State.STOPPING and abs(self.speed_ref_mm_s) < cfg.stopped_speed_mm_s:
            self.speed_ref_mm_s = 0.0
            self.state = State.FAULT if self.fault_latched else State.IDLE

    def calibrating(self, now: float) -> bool:
        """In the standstill calibration hold after an ARM (``calibration_hold_s``, only
        with the estimator): ARMED, motor braked, the estimator learning the gyro bias
        from its zero-velocity updates; a nonzero target waits for the hold to end."""
        hold = self.config.calibration_hold_s if self.estimator is not None else 0.0
        return self.state is State.ARMED and now - self._armed_s < hold - _TIME_EPS_S

    def _apply_requests(self) -> None:
        for request in self._in.requests:
            if request is Request.ARM and self.state is State.IDLE:
                self.state = State.ARMED
                self._armed_s = self.now
                self._used_token, self.arm_token = self.arm_token, self._new_token()
                self.acknowledged = request
            elif request is Request.DISARM:
                if self.state in (State.ARMED, State.RUNNING):
                    self.state = State.STOPPING
                self.acknowledged = request
            elif request is Request.CLEAR and self.state is State.FAULT:
                self.fault = Fault.NONE
                self.state = State.IDLE
                self.acknowledged = request
        self._in.requests.clear()

    def _control(self, dt: float) -> None:
        cfg = self.config
        cal = cfg.calibration
        drive = self.state in (State.RUNNING, State.STOPPING)
        total = self._in.shaft_total
        if not drive or total is None:
            self.duty = 0.0
            self._integral_rad = 0.0
            self._last_shaft_total = total
            self._shaft_periods = 0
            self._w_meas = 0.0
            return
        if self.state is State.STOPPING and self.now - self._in.shaft_time > \
                _TRUSTED_SHAFT_PERIODS * dt + _TIME_EPS_S:
            # a controlled stop on a measurement it no longer has: brake open-loop
            self._brake_open_loop()
            self._integral_rad = 0.0
            return
        turn = cal.drive.shaft_rad_per_count
        w_ref = cal.drive.shaft_rad_s_for(self.speed_ref_mm_s)
        if self._last_shaft_total is None or self._shaft_periods > 0:
            # a new encoder sample: speed and position error over the encoder periods
            # since the last one (more than one when frames were lost)
            last = self._last_shaft_total if self._last_shaft_total is not None else total
            span = dt * min(max(self._shaft_periods, 1), _MAX_STEP_PERIODS)
            moved_rad = (total - last) * turn
            self._last_shaft_total = total
            self._shaft_periods = 0
            self._w_meas = moved_rad / span
            integral = self._integral_rad + w_ref * span - moved_rad
        else:  # no new sample this period (a lost frame): hold measurement and integral
            integral = self._integral_rad
        w_meas = self._w_meas
        error = w_ref - w_meas
        feed_forward = w_ref / (cal.shaft_rad_s_per_volt * cal.supply_voltage_v)
        duty = feed_forward + cfg.kp_duty_per_rad_s * error + cfg.ki_duty_per_rad * integral
        limit = cfg.duty_limit
        if abs(duty) > limit:  # anti-windup: keep the integral where the output saturates
            duty = math.copysign(limit, duty)
            if (integral - self._integral_rad) * duty < 0.0:
                self._integral_rad = integral
        else:
            self._integral_rad = integral
        self.duty = duty

    def _measure_track_speed(self, dt: float) -> None:
        totals = self._in.sprocket_totals
        if totals is not None and self._last_sprocket_totals is not None:
            mm_per_count = self.config.calibration.drive.sprocket_mm_per_count
            moved = sum(totals) - sum(self._last_sprocket_totals)
            self.measured_speed_mm_s = moved / 3.0 * mm_per_count / dt
        self._last_sprocket_totals = totals

    def _send(self, msg: can.Message) -> None:
        """Send through the bus port; an interface that refuses (bus-off, a full transmit
        queue, a driver error) puts the firmware in its safe state with BUS_ERROR."""
        try:
            self.bus.send(msg)
        except can.CanError:
            self.counters.send_errors += 1
            self.latch_fault(Fault.BUS_ERROR)

    def _send_outputs(self) -> None:
        """Heartbeat and status first, the motor command last: in lockstep the plant
        proceeds on the motor command, so everything else of this cycle precedes it."""
        codec, e2e = self.codec, self.e2e
        drive = self.state in (State.RUNNING, State.STOPPING)
        if self.steps % self._every["FW_Heartbeat"] == 0:
            self._send(codec.message("FW_Heartbeat", {
                "State": self._state_code[self.state.value],
                "Fault": self._fault_code[self.fault.value],
                "AckRequest": self._ack_code[self.acknowledged.value],
                "ArmToken": self.arm_token,
            }, e2e))
        if self.steps % self._every["FW_Status"] == 0:
            self._send(codec.message("FW_Status", {
                "Clamped": int(self.clamped),
                "FaultLatched": int(self.fault_latched),
                "TargetSpeed": self._in.host_target_mm_s,
                "MeasuredSpeed": self.measured_speed_mm_s,
                "RejectedFrames": min(self.counters.rejected, 65535),
            }, e2e))
        if self.estimator is not None:
            for name, signals in self.estimator.frame_signals():
                self._send(codec.message(name, signals, e2e))
        self._driving = drive
        self._send(codec.message("FW_MotorCommand", {
            "Mode": 1 if drive else 0,
            "Duty": self.duty * 100.0,
            "SyncCycle": self.cycle,
        }, e2e))
