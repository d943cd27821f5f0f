"""Firmware configuration: limits, timeouts, controller gains; the robot calibration
(:mod:`firmware_model.calibration`), the estimator's and the plausibility checks'."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from firmware_model.calibration import RobotCalibration
from firmware_model.estimator import EstimatorConfig
from firmware_model.plausibility import PlausibilityConfig
from inpipe.errors import ConfigError


@dataclass(frozen=True)
class FirmwareConfig:
    """Behaviour of the firmware. Times in seconds, speeds in mm/s."""

    calibration: RobotCalibration
    control_period_s: float = 0.02
    host_timeout_s: float = 0.1
    #: Input-shaft encoder silence that latches SENSOR_TIMEOUT (docs/safety-checks.md).
    sensor_timeout_s: float = 0.15
    max_speed_mm_s: float = 100.0  # host targets beyond this are clamped and reported
    accel_limit_mm_s2: float = 100.0  # ramp limit of the speed reference
    stop_decel_mm_s2: float = 200.0  # ramp used for controlled stops
    #: PI on input-shaft speed error (duty per rad/s, duty per rad).
    kp_duty_per_rad_s: float = 0.01
    ki_duty_per_rad: float = 1.0
    duty_limit: float = 0.95
    #: Below this reference speed a stopping robot is considered stopped.
    stopped_speed_mm_s: float = 0.5
    #: Slip/odometry estimator (firmware_model/estimator.py); None: not run.
    estimator: EstimatorConfig | None = None
    #: Standstill calibration: after an ARM the firmware stays ARMED this long (motor
    #: braked, the self-locking worm holds the robot) before a nonzero target takes it to
    #: RUNNING, so the estimator's zero-velocity updates learn the gyro bias. Only when
    #: the estimator runs (nothing to calibrate otherwise); 0: no hold. Why 3 s:
    #: docs/calibration-hold.md.
    calibration_hold_s: float = 3.0
    #: Seed of the ARM-token generator (the simulation's stand-in for the MCU's
    #: hardware random source; fixed, so a replayed log re-arms the same way).
    arm_token_seed: int = 0
    #: Physics checks of the sensor values (firmware_model/plausibility.py).
    plausibility: PlausibilityConfig = field(default_factory=PlausibilityConfig)
    #: The power stage's command watchdog: it brakes once the last motor command is this
    #: old, and drives again only after a BRAKE command (a latched driver enable). The
    #: firmware's own steps may be at most ``max_step_gap_s`` apart (docs/stalls.md).
    power_stage_timeout_s: float = 0.1

    @property
    def max_step_gap_s(self) -> float:
        """Longest time between two control steps (two motor commands) before the
        firmware latches OVERRUN: the power stage's timeout less one control period, the
        transport's and the power stage's own sampling margin. Beyond it the power stage
        may have braked, so driving on would drive out of a brake without an ARM."""
        return self.power_stage_timeout_s - self.control_period_s

    def __post_init__(self) -> None:
        for name in ("control_period_s", "host_timeout_s", "sensor_timeout_s",
                     "max_speed_mm_s", "accel_limit_mm_s2", "stop_decel_mm_s2",
                     "duty_limit", "power_stage_timeout_s"):
            value = getattr(self, name)
            if not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"firmware {name}: must be positive, got {value}")
        if not math.isfinite(self.calibration_hold_s) or self.calibration_hold_s < 0.0:
            raise ConfigError("firmware calibration_hold_s: must be >= 0, got "
                              f"{self.calibration_hold_s}")
        if self.power_stage_timeout_s <= self.control_period_s:
            raise ConfigError("firmware power_stage_timeout_s: must be longer than the "
                              "control period")
        if self.duty_limit > 1.0:
            raise ConfigError("firmware duty_limit: at most 1")
        if self.estimator is not None and self.estimator.drive != self.calibration.drive:
            raise ConfigError("firmware: the estimator's drive calibration differs from the "
                              "firmware's (give both the same DriveCalibration)")
