"""Model of the robot's motor-driver firmware; talks only through its ports."""

from firmware_model.config import FirmwareConfig, RobotCalibration
from firmware_model.firmware import Counters, Fault, Firmware, Request, State
from firmware_model.ports import BusPort, Clock

__all__ = [
    "BusPort",
    "Clock",
    "Counters",
    "Fault",
    "Firmware",
    "FirmwareConfig",
    "Request",
    "RobotCalibration",
    "State",
]
