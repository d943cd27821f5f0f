"""Test doubles: a list-backed bus port and helpers to drive the firmware by hand."""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import can

from dbc import Codec, E2EState
from firmware_model import Fault, Firmware, State
from hil.runners.drivers import LockstepDriver
from hil.wiring import firmware_config_from
from sim_plant import PAPER_ROBOT

#: Largest change of the fake shaft's counts per cycle from one cycle to the next (40
#: counts = 12 mm/s per period, well inside the firmware's jump limit).
MAX_STEP_CHANGE = 40


class ListBus:
    """Minimal BusPort: frames to deliver in ``inbox``, frames sent in ``sent``."""

    def __init__(self) -> None:
        self.inbox: deque[can.Message] = deque()
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        return self.inbox.popleft() if self.inbox else None


class Driver:
    """Feeds a firmware model cycle by cycle as the plant and host would."""

    def __init__(self, codec: Codec, **config: Any) -> None:
        self.codec = codec
        self.bus = ListBus()
        self.fw = Firmware(self.bus, firmware_config_from(PAPER_ROBOT, codec, "three_output", True,
                                                          **config), codec)
        #: The lockstep driver that feeds the firmware its frames and SYNCs.
        self.lockstep = LockstepDriver(self.fw, self.bus)
        self.plant_e2e = E2EState()
        self.host_e2e = E2EState()
        self.cycle = 0
        self.shaft = 0
        self.shaft_step = 0  # counts per cycle now: it follows the asked step gradually
        self.period = self.fw.config.control_period_s
        self.current = 0.5  # motor current reported, A
        #: Send the sprocket encoders, odometer wheel and accelerometer too.
        self.tracks = False
        self.track_offsets = (0, 0, 0)  # counts added to each sprocket (a broken law)
        #: Every sensor frame the driver sent, in order (for replays).
        self.history: list[can.Message] = []
        self.frozen_shaft: int | None = None  # shaft count reported instead (frozen)
        self.frozen_a: int | None = None  # sprocket A count reported instead (frozen)
        self.odometer_offset_mm = 0.0  # body travel beyond the tracks' (slip, sliding)
        self.accel = (9.81, 0.0, 0.0)  # specific force, m/s^2 (climbing: g forward)
        self.supply_v = 24.0  # supply voltage reported, V
        #: With ``tracks``: the turn rate (rad/s) and the modules' compressions (mm,
        #: every fifth cycle, the frame's 100 ms) to send too (None: not sent).
        self.gyro: tuple[float, float, float] | None = None
        self.springs: tuple[float, float, float] | None = None

    def host(self, request: str = "NONE", target: float = 50.0) -> can.Message:
        codes = {v: k for k, v in self.codec.choices("HOST_Command", "Request").items()}
        token = self.fw.arm_token if request == "ARM" else 0
        msg = self.codec.message("HOST_Command", {"Request": codes[request],
                                                  "TargetSpeed": target,
                                                  "ArmToken": token}, self.host_e2e)
        self.bus.inbox.append(msg)
        return msg

    def cycle_frames(self, shaft_step: int = 0, sensors: bool = True,
                     extra: Sequence[can.Message] = ()) -> list[can.Message]:
        """Plant's frames for one cycle, then SYNC; returns what the firmware sent. The
        shaft's speed follows ``shaft_step`` (counts per cycle) by at most
        ``MAX_STEP_CHANGE`` a cycle, as a real drivetrain accelerates. With ``tracks``
        set the sprocket encoders follow the differential's speed law (each track at
        shaft / G, plus ``track_offsets``), and the odometer wheel and accelerometer
        report the body moving with them; ``extra`` frames go after the sensors."""
        change = max(-MAX_STEP_CHANGE, min(MAX_STEP_CHANGE, shaft_step - self.shaft_step))
        self.shaft_step += change
        self.shaft += self.shaft_step
        if sensors:
            self.bus.inbox.append(self.codec.message(
                "PLANT_MotorEncoder", {"ShaftCount": self.shaft if self.frozen_shaft is None
                                       else self.frozen_shaft, "MotorCurrent": self.current,
                                       "SupplyVoltage": self.supply_v}, self.plant_e2e))
            if self.tracks:
                self.bus.inbox.extend(self.track_frames())
        self.history.extend(m for m in self.bus.inbox if m.arbitration_id != 0x50)
        self.bus.inbox.extend(extra)
        self.bus.inbox.append(self.codec.message(
            "SIM_Sync", {"SimTime": self.cycle * self.period, "Cycle": self.cycle}))
        self.cycle += 1
        before = len(self.bus.sent)
        self.lockstep.poll()
        return self.bus.sent[before:]

    def track_counts(self) -> tuple[int, int, int]:
        cal = self.fw.config.calibration.drive
        per_shaft = cal.sprocket_encoder_cpr / (cal.shaft_encoder_cpr * cal.differential_ratio)
        base = math.floor(self.shaft * per_shaft)
        a, b, c = self.track_offsets
        return base + a if self.frozen_a is None else self.frozen_a, base + b, base + c

    def track_frames(self) -> list[can.Message]:
        """This cycle's sprocket, odometer and accelerometer frames."""
        a, b, c = self.track_counts()
        cal = self.fw.config.calibration
        mm = self.shaft * math.pi * cal.drive.sprocket_diameter_mm / (
            cal.drive.differential_ratio * cal.drive.shaft_encoder_cpr)
        odo = round((mm + self.odometer_offset_mm) / (cal.odometer_mm_per_count or 1.0))
        more = []
        if self.gyro is not None:
            more.append(self.codec.message("PLANT_ImuGyro", dict(zip(
                ("GyroX", "GyroY", "GyroZ"), self.gyro, strict=True)), self.plant_e2e))
        if self.springs is not None and self.cycle % 5 == 0:
            more.append(self.codec.message("PLANT_Springs", dict(zip(
                ("CompressionA", "CompressionB", "CompressionC"), self.springs, strict=True)),
                self.plant_e2e))
        return [*more,
            self.codec.message("PLANT_TrackEncoders", {"CountA": a, "CountB": b, "CountC": c},
                               self.plant_e2e),
            self.codec.message("PLANT_Odometer", {"OdometerCount": odo}, self.plant_e2e),
            self.codec.message("PLANT_ImuAccel", {"AccelX": self.accel[0], "AccelY":
                                                  self.accel[1], "AccelZ": self.accel[2]},
                               self.plant_e2e),
        ]

    def decoded(self, frames: list[can.Message], name: str) -> list[dict[str, float]]:
        out = []
        for f in frames:
            d = self.codec.decode(f)
            if d.name == name:
                out.append(dict(d.signals))
        return out


#: Shaft counts per cycle of :func:`running`: about 49 mm/s.
STEP = 160


def running(codec: Codec, **config: Any) -> Driver:
    """A driver whose firmware runs at about 49 mm/s with every sensor frame, no fault."""
    d = Driver(codec, **config)
    d.tracks = True
    d.host("ARM", 50.0)
    for k in range(40):
        if k % 2 == 0:
            d.host("NONE", 50.0)
        d.cycle_frames(STEP)
    if d.fw.state is not State.RUNNING or d.fw.fault is not Fault.NONE:
        raise AssertionError(f"not running: {d.fw.state}, {d.fw.fault}")
    return d


def until_fault(drv: Driver, cycles: int = 20, each: Callable[[int], None] | None = None,
                step: int = STEP) -> float | None:
    """Cycles until a fault latches; the firmware time it took (None: never)."""
    t0 = drv.fw.now
    for k in range(cycles):
        if each is not None:
            each(k)
        if k % 2 == 0:
            drv.host("NONE", 50.0)
        drv.cycle_frames(step)
        if drv.fw.fault is not Fault.NONE:
            return drv.fw.now - t0
    return None


def sample_frames(n: int, codec: Codec | None = None) -> list[can.Message]:
    """``n`` valid frames of the DBC (encoder, heartbeat, sync in turn), 1 ms apart, for
    log-format tests that need frames but no run."""
    from dbc import load_codec

    codec = codec or load_codec()
    e2e = E2EState()
    out = []
    for k in range(n):
        kind = k % 3
        if kind == 0:
            msg = codec.message("PLANT_MotorEncoder", {"ShaftCount": k % 65536,
                                                       "MotorCurrent": 0.5,
                                                       "SupplyVoltage": 24.0}, e2e)
        elif kind == 1:
            msg = codec.message("FW_Heartbeat", {"State": 3, "Fault": 0, "AckRequest": 0,
                                           "ArmToken": 1}, e2e)
        else:
            msg = codec.message("SIM_Sync", {"SimTime": k * 1e-3, "Cycle": k})
        msg.timestamp = k * 1e-3
        out.append(msg)
    return out

