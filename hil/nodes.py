"""The plant and host nodes: each owns a bus and speaks only in DBC frames.

The plant node wraps the simulator: it turns sensor readings and ground truth into
frames, owns the lockstep clock (SIM_Sync), stamps every frame of a cycle with simulated
time, and waits for the firmware's motor command before integrating the next period.
The host node plays the operator: arm, then command the scenario's target speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from dbc import Codec, Decoded, E2EState, frame_bits_worst_case
from dbc.counter import FreshnessCheck, Verdict
from hil.analysis.recorder import Recorder
from inpipe.errors import FrameError, WaitTimeoutError
from sim_plant import DriveInput, Plant


class PlantNode:
    """Simulator on the bus: sensor frames, truth frames and SYNC out; motor command in."""

    def __init__(self, plant: Plant, bus: can.BusABC, codec: Codec, period_s: float,
                 recorder: Recorder) -> None:
        self.plant = plant
        self.bus = bus
        self.codec = codec
        self.period_s = period_s
        self.recorder = recorder
        self.bitrate = codec.bitrate
        self.e2e = E2EState()
        self.cycle = 0
        self.drive = DriveInput(brake=True)
        self.rejected = 0
        #: Motor commands whose Mode the power stage does not know (it brakes on them).
        self.unknown_modes = 0
        #: The power stage's latched enable: once it has braked for a lost command
        #: stream (:meth:`trip`) it stays braked until a BRAKE command re-enables it; the
        #: DRIVE commands it refused meanwhile are counted.
        self.tripped = False
        self.trips = 0
        self.drive_refused = 0
        #: E2E alive-counter freshness of the motor commands (rejections add to
        #: ``rejected``), judged on the plant's clock.
        self.freshness = FreshnessCheck()
        self._command_cycle_s = codec.info("FW_MotorCommand").cycle_time_s or period_s
        self._drive_mode = {v: k for k, v in codec.choices("FW_MotorCommand", "Mode").items()
                            }["DRIVE"]
        #: Called with every received frame the checks refused.
        self.on_reject: Callable[[can.Message], None] | None = None
        #: Called with every motor command that passed all checks and is about to be used.
        self.on_accept: Callable[[can.Message], None] | None = None
        self._stamp = 0.0
        #: Send the odometer wheel's frame (a run option: the wheel is optional).
        self.odometer = True
        self._springs_every = max(1, round(
            (codec.info("PLANT_Springs").cycle_time_s or period_s) / period_s))
        self._sync_mask = codec.wrap_modulus("FW_MotorCommand", "SyncCycle") - 1
        #: Cycles between the host's commands, and the frames the host sends (DBC).
        self._host_every = max(1, round(
            (codec.info("HOST_Command").cycle_time_s or period_s) / period_s))
        self._host_ids = frozenset(m.frame_id for m in codec.messages if "HOST" in m.senders)
        #: Send SIM_Sync and match each motor command to its cycle (lockstep); False on
        #: the wall clock, where the firmware runs its own period.
        self.sync = True
        #: Send the simulation-only truth frames (False: only what the robot sends).
        self.truth_frames = True
        #: Wall-clock stamps (seconds from the run's start) instead of simulated time.
        self.wall_stamp: Callable[[], float] | None = None
        #: Stamp of the last PLANT_MotorEncoder sent (the period's first sensor frame).
        self.encoder_sent_s = 0.0

    @property
    def time_s(self) -> float:
        return self.cycle * self.period_s

    def _stamped(self, msg: can.Message) -> can.Message:
        if self.wall_stamp is not None:
            msg.timestamp = self.wall_stamp()
            return msg
        msg.timestamp = self._stamp
        self._stamp += frame_bits_worst_case(len(msg.data)) / self.bitrate
        return msg

    def _send(self, name: str, signals: dict[str, float | int], protected: bool = True) -> None:
        msg = self._stamped(self.codec.message(name, signals, self.e2e if protected else None,
                                               timestamp=0.0))
        self.bus.send(msg)
        self.recorder.record(msg)
        if name == "PLANT_MotorEncoder":
            self.encoder_sent_s = msg.timestamp

    def send_cycle(self) -> None:
        """Sensor frames, ground truth, then SIM_Sync for this cycle (truth and SYNC
        only when ``truth_frames`` and ``sync`` are set)."""
        self._stamp = self.time_s
        r = self.plant.sense()
        t = self.plant.truth()
        self._send("PLANT_MotorEncoder", {"ShaftCount": r.shaft_count,
                                          "MotorCurrent": r.motor_current_a,
                                          "SupplyVoltage": r.supply_voltage_v})
        a, b, c = r.sprocket_counts
        self._send("PLANT_TrackEncoders", {"CountA": a, "CountB": b, "CountC": c})
        gx, gy, gz = r.gyro_rad_s
        self._send("PLANT_ImuGyro", {"GyroX": gx, "GyroY": gy, "GyroZ": gz})
        ax, ay, az = r.accel_m_s2
        self._send("PLANT_ImuAccel", {"AccelX": ax, "AccelY": ay, "AccelZ": az})
        if self.cycle % self._springs_every == 0:
            ca, cb, cc = r.compression_mm
            self._send("PLANT_Springs", {"CompressionA": ca, "CompressionB": cb,
                                         "CompressionC": cc})
        if self.odometer:
            self._send("PLANT_Odometer", {"OdometerCount": self.plant.odometer_count()})
        if self.truth_frames:
            self._send("SIM_TruthBody", {"Position": t.position_mm, "Speed": t.speed_mm_s,
                                         "Segment": t.segment}, protected=False)
            sa, sb, sc = t.slip
            self._send("SIM_TruthSlip", {"SlipA": sa, "SlipB": sb, "SlipC": sc},
                       protected=False)
        if self.sync:
            self._send("SIM_Sync", {"SimTime": self.time_s, "Cycle": self.cycle},
                       protected=False)

    def wait_command(self, timeout_s: float, host_timeout_s: float | None = None) -> bool:
        """Receive this cycle's frames up to the barrier, then record them canonically.

        The barrier is this cycle's FW_MotorCommand and, when ``host_timeout_s`` is given
        and the host's command is due this cycle (HOST_Command's cycle time over the
        control period, both from the DBC), a HOST_Command. The frames are recorded host's
        first, then all others, each in arrival order: nodes in separate processes then
        record the same bytes as a single-process run, where the host's frames always
        queue first. Timeouts are wall-clock (0 in a single-process run, where every frame
        is already queued). Without the motor command the plant keeps the last one and
        raises :class:`WaitTimeoutError`; without the host's command it returns False.
        """
        start = time.monotonic()
        need_host = host_timeout_s is not None and self.cycle % self._host_every == 0
        held: list[can.Message] = []
        got_command = False
        try:
            while not got_command or need_host:
                limit = timeout_s if not got_command else (host_timeout_s or 0.0)
                msg = self.bus.recv(timeout=max(0.0, start + limit - time.monotonic()))
                if msg is None:
                    if not got_command:
                        raise WaitTimeoutError(
                            f"lockstep: no FW_MotorCommand for cycle {self.cycle} "
                            f"within {timeout_s:g} s")
                    return False
                held.append(msg)
                if msg.arbitration_id in self._host_ids:
                    need_host = False
                elif not got_command:
                    got_command = self._take_command(msg)
            return True
        finally:
            held.sort(key=lambda m: m.arbitration_id not in self._host_ids)  # stable
            for msg in held:
                msg.is_rx = True  # socketcan marks a local sender's frames as "T"
                self.recorder.record(self._stamped(msg))

    def _take_command(self, msg: can.Message, now: float | None = None) -> bool:
        """Use ``msg`` if it is a valid FW_MotorCommand (in lockstep: this cycle's),
        judging its freshness at ``now`` (default: this cycle's simulated time)."""
        now = self.time_s if now is None else now
        if msg.arbitration_id != self.codec.info("FW_MotorCommand").frame_id:
            return False
        try:
            d = self.codec.decode(msg)
        except FrameError:
            return self._refuse(msg)
        if d.counter is not None:
            if self.freshness.check(d.name, d.counter, bytes(msg.data), now,
                                    self._command_cycle_s) is not Verdict.FRESH:
                return self._refuse(msg)
            self.freshness.commit(d.name, d.counter, bytes(msg.data), now)
        if self.sync and int(d.signals["SyncCycle"]) != self.cycle & self._sync_mask:
            return False
        if self.on_accept is not None:
            self.on_accept(msg)
        mode = int(d.signals["Mode"])
        if mode != self._drive_mode and mode not in self.codec.choices("FW_MotorCommand",
                                                                       "Mode"):
            self.unknown_modes += 1
        if self.tripped:
            if mode == self._drive_mode:  # no drive out of a watchdog brake
                self.drive_refused += 1
                return True
            self.tripped = False  # a BRAKE command: the enable is given back
        # the power stage drives only on DRIVE: BRAKE and any mode it does not know brake
        self.drive = DriveInput(brake=mode != self._drive_mode,
                                duty=float(d.signals["Duty"]) / 100.0)
        return True

    def trip(self) -> None:
        """The power stage's command watchdog fired (no valid motor command for its
        timeout): brake, and keep braking until a BRAKE command comes (a latched driver
        enable, as real motor drivers have), so a firmware that wakes from a stall
        cannot drive on where it left off; only its BRAKE and then DRIVE can."""
        if not self.tripped:
            self.trips += 1
        self.tripped = True
        self.drive = DriveInput(brake=True)

    def _refuse(self, msg: can.Message) -> bool:
        self.rejected += 1
        if self.on_reject is not None:
            self.on_reject(msg)
        return False

    def take_command(self, msg: can.Message, now: float) -> bool:
        """On the wall clock: use ``msg``, received at ``now``, if it is a valid motor
        command (the power stage then applies it until the next one)."""
        return self._take_command(msg, now)

    def integrate(self) -> None:
        self.plant.step(self.period_s, self.drive)
        self.cycle += 1


class HostNode:
    """Operator: arms the firmware and commands a target speed, paced by SIM_Sync.

    Requests are levels, sent with every command while they stand: ARM (with the token
    the firmware's heartbeat offers) while the firmware is IDLE and the operator wants it
    armed and the robot is on the bus (its encoder frames seen); DISARM on every command
    from ``disarm_at_s`` on (the operator's stop), so a
    lost or refused frame delays the DISARM by one period, never loses it.
    """

    def __init__(self, bus: can.BusABC, codec: Codec, target_mm_s: float,
                 disarm_at_s: float | None = None) -> None:
        self.bus = bus
        self.codec = codec
        self.target_mm_s = target_mm_s
        self.disarm_at_s = disarm_at_s
        self.e2e = E2EState()
        self.fw_state: str | None = None
        self.fw_fault: str | None = None
        self.fw_ack: str | None = None
        self.arm_token: int | None = None
        #: The robot's sensor frames have been seen: only then is there a robot to arm.
        self.robot_seen = False
        self.first_command_s: float | None = None
        #: The operator's actions: (time, "ARM" | "DISARM"), each when first sent.
        self.actions: list[tuple[float, str]] = []
        self._period = codec.info("HOST_Command").cycle_time_s or 0.04
        #: The host's command period (DBC), for a driver pacing it on a clock.
        self.period_s = self._period
        self._next_s = 0.0
        self._states = codec.choices("FW_Heartbeat", "State")
        self._faults = codec.choices("FW_Heartbeat", "Fault")
        self._acks = codec.choices("FW_Heartbeat", "AckRequest")
        self._requests = {v: k for k, v in codec.choices("HOST_Command", "Request").items()}
        self._command_id = codec.info("HOST_Command").frame_id
        self._wanted = frozenset(codec.info(name).frame_id for name in
                                 ("PLANT_MotorEncoder", "FW_Heartbeat", "SIM_Sync",
                                  "HOST_Command", *self.EXTRA_FRAMES))
        #: Another host's command frame seen on the bus (its bus never hands this node
        #: its own frames: :class:`hil.buses.OwnFrameFilter`): the host stops sending
        #: and says why. None: no other host seen.
        self.conflict: str | None = None
        #: Frames the host reads that failed to decode (CRC, length: E2E errors).
        self.bad_frames = 0
        #: When this host began its DISARMs after the conflict, and whether they are
        #: over (the host has stopped: it sends nothing more).
        self._conflict_s: float | None = None
        self.done = False

    def poll(self) -> None:
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.handle(msg)

    def handle(self, msg: can.Message) -> None:
        if msg.arbitration_id not in self._wanted:
            return  # the acceptance filter: only what the operator's station reads
        try:
            d = self.codec.decode(msg)
        except FrameError:
            self.bad_frames += 1
            return
        if d.name == "HOST_Command":  # intact (E2E): another host's, never an echo
            if self.conflict is None:
                self.conflict = (f"another host is sending HOST_Command (0x"
                                 f"{self._command_id:03X}) on this bus: two operators "
                                 f"would drive one robot; stop the other host first")
            return
        if d.name == "PLANT_MotorEncoder":
            self.robot_seen = True
        elif d.name == "FW_Heartbeat":
            self.fw_state = self._states.get(int(d.signals["State"]))
            self.fw_fault = self._faults.get(int(d.signals["Fault"]))
            self.fw_ack = self._acks.get(int(d.signals["AckRequest"]))
            self.arm_token = int(d.signals["ArmToken"])
        elif d.name == "SIM_Sync":
            self.on_time(float(d.signals["SimTime"]))
        self.on_frame(d)

    #: Frames a subclass reads besides the base's (handed to :meth:`on_frame`).
    EXTRA_FRAMES: tuple[str, ...] = ()

    def on_frame(self, d: Decoded) -> None:
        """Every frame the host reads (the base's and :attr:`EXTRA_FRAMES`), decoded,
        after the base has used it."""

    def decide(self, now_s: float) -> tuple[str, float]:
        """This period's request wish and target speed: "ARM" (sent only while the
        firmware is IDLE with a token on offer and the robot seen), "DISARM" or "NONE".
        The base: armed at the scenario's target until ``disarm_at_s``."""
        if self.disarm_at_s is not None and now_s + 1e-9 >= self.disarm_at_s:
            return "DISARM", 0.0
        return "ARM", self.target_mm_s

    #: After another host is seen: DISARM for this long, then silence (:attr:`done`).
    CONFLICT_DISARM_S = 1.0


    def on_time(self, now_s: float) -> None:
        if now_s + 1e-9 < self._next_s or self.done:
            return
        self._next_s += self._period
        if self.conflict is not None:
            # never drive beside another host: DISARM (levels) for a while, then stop
            if self._conflict_s is None:
                self._conflict_s = now_s
            if now_s - self._conflict_s >= self.CONFLICT_DISARM_S:
                self.done = True
                return
        request, target = ("DISARM", 0.0) if self.conflict is not None else \
            self.decide(now_s)
        if request == "ARM" and not (self.fw_state == "IDLE" and self.arm_token is not None
                                     and self.robot_seen):
            request = "NONE"
        if request != "NONE" and (not self.actions or self.actions[-1][1] != request):
            self.actions.append((now_s, request))
        self.bus.send(self.codec.message("HOST_Command", {
            "Request": self._requests[request], "TargetSpeed": target,
            "ArmToken": (self.arm_token or 0) if request == "ARM" else 0}, self.e2e))
        if self.first_command_s is None and target != 0.0:
            self.first_command_s = now_s
