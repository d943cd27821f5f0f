"""Test doubles: a list-backed bus port and helpers to drive the firmware by hand."""

from __future__ import annotations

from collections import deque

import can

from dbc import Codec, E2EState
from firmware_model import Firmware
from hil.wiring import firmware_config_from
from sim_plant import PAPER_ROBOT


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
        self.period = self.fw.config.control_period_s

    def host(self, request: str = "NONE", target: float = 50.0) -> can.Message:
        codes = {v: k for k, v in self.codec.choices("HOST_Command", "Request").items()}
        msg = self.codec.message("HOST_Command", {"Request": codes[request],
                                                  "TargetSpeed": target}, self.host_e2e)
        self.bus.inbox.append(msg)
        return msg

    def cycle_frames(self, shaft_step: int = 0, sensors: bool = True) -> list[can.Message]:
        """Plant's frames for one cycle, then SYNC; returns what the firmware sent."""
        self.shaft += shaft_step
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
            msg = codec.message("FW_Heartbeat", {"State": 3, "Fault": 0}, e2e)
        else:
            msg = codec.message("SIM_Sync", {"SimTime": k * 1e-3, "Cycle": k})
        msg.timestamp = k * 1e-3
        out.append(msg)
    return out
