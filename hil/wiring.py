"""Builds the firmware's configuration and calibration from the plant's parameters.

The firmware model does not import the plant: its calibration is what hil/ tells it,
taken from the one parameters module (``sim_plant.params``) and the DBC's cycle times.
"""

from __future__ import annotations

from typing import Any

from dbc import Codec
from firmware_model import DriveCalibration, FirmwareConfig, RobotCalibration
from firmware_model.calibration import SpringCalibration
from firmware_model.estimator import EstimatorConfig
from firmware_model.map_match import MapSegment, PipeMap
from inpipe.errors import ConfigError
from sim_plant import DIFFERENTIALS
from sim_plant.network import Network
from sim_plant.params import GRAVITY_M_S2, RobotParams


def drive_calibration_from(params: RobotParams,
                           differential: str = "three_output") -> DriveCalibration:
    """Sprockets, encoders and the differential's speed law (an unknown differential:
    the symmetric law)."""
    return DriveCalibration(
        differential_ratio=params.differential_ratio,
        sprocket_diameter_mm=params.sprocket_diameter_mm,
        shaft_encoder_cpr=params.shaft_encoder_cpr,
        sprocket_encoder_cpr=params.sprocket_encoder_cpr,
        differential_weights=DIFFERENTIALS.get(differential) or (1 / 3, 1 / 3, 1 / 3),
    )


def calibration_from(params: RobotParams, differential: str = "three_output",
                     odometer: bool = True) -> RobotCalibration:
    return RobotCalibration(
        drive=drive_calibration_from(params, differential),
        shaft_rad_s_per_volt=1.0 / (params.worm_ratio * params.motor_torque_constant_nm_per_a),
        supply_voltage_v=params.supply_voltage_v,
        gravity_m_s2=GRAVITY_M_S2,
        odometer_mm_per_count=params.odometer_mm_per_count if odometer else None,
        springs=SpringCalibration(
            preload_mm=params.spring_preload_mm, max_mm=params.spring_max_mm,
            contact_length_mm=params.contact_length_mm,
            weight_compression_mm=params.mass_kg * GRAVITY_M_S2
            / params.module_stiffness_n_per_mm),
    )


def control_period_s(codec: Codec) -> float:
    """The control period is the motor command's cycle time in the DBC."""
    period = codec.info("FW_MotorCommand").cycle_time_s
    if period is None:
        raise ValueError("FW_MotorCommand has no GenMsgCycleTime in the DBC")
    return period


def firmware_config_from(params: RobotParams, codec: Codec, differential: str = "three_output",
                         odometer: bool = True, **overrides: Any) -> FirmwareConfig:
    """The firmware's configuration; a :class:`ConfigError` when the robot's nominal
    track speed (the speed the host commands) is beyond the firmware's speed limit, which
    would clamp every command."""
    config = FirmwareConfig(calibration=calibration_from(params, differential, odometer),
                            control_period_s=control_period_s(codec),
                            power_stage_timeout_s=params.power_stage_timeout_s, **overrides)
    nominal = params.nominal_track_speed_mm_s
    if not nominal <= config.max_speed_mm_s:
        raise ConfigError(
            f"the robot's nominal track speed {nominal:.4g} mm/s (input_speed_rpm / "
            f"differential_ratio x pi sprocket_diameter_mm) is beyond the firmware's "
            f"limit of {config.max_speed_mm_s:g} mm/s")
    return config


def pipe_map_for(network: Network, params: RobotParams) -> PipeMap:
    """The network as the firmware's map: segment lengths and curvatures, the robot's
    launch position (its centre L_R / 2 into the first segment, as the plant starts it)
    and its contact length (over which the turn rate ramps at a joint)."""
    return PipeMap(
        segments=tuple(MapSegment(seg.name, seg.s_start_mm, seg.length_mm,
                                  0.0 if seg.radius_mm is None else 1.0 / seg.radius_mm)
                       for seg in network.segments),
        start_mm=params.robot_length_mm / 2.0,
        contact_length_mm=params.contact_length_mm)


def estimator_config_for(params: RobotParams, network: Network, differential: str,
                         map_matching: bool = True) -> EstimatorConfig:
    """What the firmware is told: robot calibration, pipe radius, differential law and,
    with ``map_matching``, the pipe map."""
    if differential not in DIFFERENTIALS:
        raise ConfigError(f"unknown differential {differential!r}")
    return EstimatorConfig(
        pipe_inner_radius_mm=network.pipe_inner_radius_mm,
        drive=drive_calibration_from(params, differential),
        odometer_wheel_diameter_mm=params.odometer_wheel_diameter_mm,
        odometer_encoder_cpr=params.odometer_encoder_cpr,
        odometer_roll_deg=params.odometer_roll_deg,
        gyro_noise_rad_s=params.gyro_noise_rad_s,
        initial_gyro_bias_std_rad_s=max(params.gyro_bias_rad_s, 1e-5),
        pipe_map=pipe_map_for(network, params) if map_matching else None,
    )
