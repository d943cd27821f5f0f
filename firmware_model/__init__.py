"""Model of the robot's motor-driver firmware; talks only through its ports."""

from firmware_model.calibration import DriveCalibration, RobotCalibration
from firmware_model.config import FirmwareConfig
from firmware_model.firmware import Counters, Fault, Firmware, Request, State
from firmware_model.ports import BusPort, Clock

__all__ = [
    "BusPort",
    "Clock",
    "Counters",
    "DriveCalibration",
    "Fault",
    "Firmware",
    "FirmwareConfig",
    "Request",
    "RobotCalibration",
    "State",
]
