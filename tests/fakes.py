"""Test doubles: a list-backed bus port and helpers to drive the firmware by hand."""

from __future__ import annotations

from collections import deque

import can

from dbc import Codec, E2EState
from firmware_model import Firmware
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

    def __init__(self, codec: Codec, **config: float) -> None:
        self.codec = codec
        self.bus = ListBus()
        self.fw = Firmware(self.bus, firmware_config_from(PAPER_ROBOT, codec, **config), codec)
        self.plant_e2e = E2EState()
        self.host_e2e = E2EState()
        self.cycle = 0
        self.shaft = 0
        self.shaft_step = 0  # counts per cycle now: it follows the asked step gradually
        self.period = self.fw.config.control_period_s

    def host(self, request: str = "NONE", target: float = 50.0) -> can.Message:
        codes = {v: k for k, v in self.codec.choices("HOST_Command", "Request").items()}
        token = self.fw.arm_token if request == "ARM" else 0
        msg = self.codec.message("HOST_Command", {"Request": codes[request],
                                                  "TargetSpeed": target,
                                                  "ArmToken": token}, self.host_e2e)
        self.bus.inbox.append(msg)
        return msg

    def cycle_frames(self, shaft_step: int = 0, sensors: bool = True) -> list[can.Message]:
        """Plant's frames for one cycle, then SYNC; returns what the firmware sent. The
        shaft's speed follows ``shaft_step`` (counts per cycle) by at most
        ``MAX_STEP_CHANGE`` a cycle, as a real drivetrain accelerates."""
        change = max(-MAX_STEP_CHANGE, min(MAX_STEP_CHANGE, shaft_step - self.shaft_step))
        self.shaft_step += change
        self.shaft += self.shaft_step
        if sensors:
            self.bus.inbox.append(self.codec.message(
                "PLANT_MotorEncoder", {"ShaftCount": self.shaft, "MotorCurrent": 0.5,
                                       "SupplyVoltage": 24.0}, self.plant_e2e))
        self.bus.inbox.append(self.codec.message(
            "SIM_Sync", {"SimTime": self.cycle * self.period, "Cycle": self.cycle}))
        self.cycle += 1
        before = len(self.bus.sent)
        self.fw.poll()
        return self.bus.sent[before:]

    def decoded(self, frames: list[can.Message], name: str) -> list[dict[str, float]]:
        out = []
        for f in frames:
            d = self.codec.decode(f)
            if d.name == name:
                out.append(dict(d.signals))
        return out
