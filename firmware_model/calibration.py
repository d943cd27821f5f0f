"""The robot's calibration as the firmware is told it (not the physics): declared once,
here, and read by the controller, the plausibility checks and the estimator alike.

hil/wiring.py builds it from the one parameters module (``sim_plant.params``); the firmware
model does not import the plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class DriveCalibration:
    """The drive train: gear ratio, sprockets, encoders and the differential's speed
    law."""

    #: G: input-shaft speed / mean output (sprocket) speed.
    differential_ratio: float
    sprocket_diameter_mm: float
    #: Counts per turn of the input shaft's and of each sprocket's encoder.
    shaft_encoder_cpr: int
    sprocket_encoder_cpr: int
    #: Speed-law weights of the outputs: input / G = sum w_i * output_i.
    differential_weights: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)

    @property
    def sprocket_mm_per_count(self) -> float:
        """Track travel per sprocket-encoder count [mm]."""
        return math.pi * self.sprocket_diameter_mm / self.sprocket_encoder_cpr

    @property
    def shaft_rad_per_count(self) -> float:
        """Input-shaft turn per shaft-encoder count [rad]."""
        return 2.0 * math.pi / self.shaft_encoder_cpr

    @property
    def shaft_mm_per_count(self) -> float:
        """Mean track travel per input-shaft count [mm]."""
        return math.pi * self.sprocket_diameter_mm / (
            self.differential_ratio * self.shaft_encoder_cpr)

    def shaft_rad_s_for(self, body_speed_mm_s: float) -> float:
        """Input-shaft speed [rad/s] that drives the tracks at ``body_speed_mm_s``."""
        return body_speed_mm_s / (self.sprocket_diameter_mm / 2.0) * self.differential_ratio


@dataclass(frozen=True)
class RobotCalibration:
    """What the firmware is told about the robot: its drive train, motor and supply,
    gravity, and the odometer wheel if one is fitted."""

    drive: DriveCalibration
    #: Input-shaft speed per volt at no load (1 / (worm ratio * back-EMF constant)),
    #: used for the feed-forward term [rad/s/V].
    shaft_rad_s_per_volt: float
    supply_voltage_v: float
    #: What the accelerometer reads at rest [m/s^2]: standard gravity, from the one
    #: parameters module (the free-fall check's reference).
    gravity_m_s2: float
    #: Body travel per odometer-wheel count [mm] (None: no wheel fitted).
    odometer_mm_per_count: float | None = None
