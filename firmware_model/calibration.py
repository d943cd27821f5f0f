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
class SpringCalibration:
    """The three wall-contact modules' springs (120 degrees apart), as the value checks
    of their compression sensors need them (docs/value-plausibility.md)."""

    #: Compression of every module in straight pipe of the pipe the robot is set up for
    #: (its free radius less the pipe's inner radius) [mm].
    preload_mm: float
    #: Travel of the linkage: beyond it a module sits on its end stop [mm].
    max_mm: float
    #: Length of a module's wall contact: in a bend of curvature K the outer ends of a
    #: straight module are pushed in by the sagitta L_c^2 K / 8 [mm].
    contact_length_mm: float
    #: The robot's weight over one module's stiffness, m g / k [mm]: the three spring
    #: forces balance the weight's component across the pipe, so the compressions'
    #: vector sum ``sum c_i u_i`` is the body's specific force across the pipe times m / k.
    weight_compression_mm: float

    @property
    def min_bend_radius_mm(self) -> float:
        """The tightest bend a module's travel allows: its sagitta L_c^2 / (8 R) at most
        the travel left above the preload [mm]."""
        travel = self.max_mm - self.preload_mm
        return math.inf if travel <= 0.0 else self.contact_length_mm ** 2 / (8.0 * travel)


@dataclass(frozen=True)
class RobotCalibration:
    """What the firmware is told about the robot: its drive train, motor and supply,
    gravity, the odometer wheel if one is fitted, and the modules' springs."""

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
    #: The modules' springs (None: not known, the spring checks are off).
    springs: SpringCalibration | None = None
