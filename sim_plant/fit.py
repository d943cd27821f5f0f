"""Does this robot fit this pipe network? Physically impossible set-ups are rejected up
front with the reason, instead of failing (or running silently wrong) in the simulation.

Each rule is a necessary condition, from the parameters of ``sim_plant/params.py``:

- the network must be longer than the robot (the run starts with the robot's rear at the
  start and ends with its front at the end);
- each module's sprocket (diameter D_s, in the plane of the pipe axis) must fit between
  the wall and the pipe axis: pipe inner radius >= D_s;
- the drive must hold the robot on the network's steepest section: the motor's stall
  torque ``k_t V / R_m`` through the worm and the differential, less the worm's friction,
  must exceed ``m g sin(theta) D_s / 2`` at the sprockets.
"""

from __future__ import annotations

import math

import numpy as np

from inpipe.errors import ConfigError
from sim_plant.network import Network
from sim_plant.params import GRAVITY_M_S2, RobotParams

#: Spacing of the samples that find the steepest section [mm].
INCLINE_STEP_MM = 5.0


def steepest_incline_deg(network: Network) -> float:
    """Largest climbing angle along the centre line (z is up), in degrees."""
    samples = np.arange(0.0, network.length_mm + INCLINE_STEP_MM, INCLINE_STEP_MM)
    rises = [network.frame_tuple(min(float(s), network.length_mm))[0][2] for s in samples]
    return math.degrees(math.asin(max(-1.0, min(1.0, max(rises)))))


def drive_torque_nm(params: RobotParams) -> float:
    """Largest torque the drive can put on the three sprockets together [N m]."""
    stall = params.motor_torque_constant_nm_per_a * params.supply_voltage_v \
        / params.motor_resistance_ohm
    at_input = stall * params.worm_ratio - params.worm_friction_nm
    return max(0.0, at_input) * params.differential_ratio


def check_fits(params: RobotParams, network: Network) -> None:
    """Raise :class:`ConfigError` naming the first rule the set-up breaks."""
    if network.length_mm <= params.robot_length_mm:
        raise ConfigError(
            f"network {network.name!r} is {network.length_mm:.1f} mm long, not longer "
            f"than the {params.robot_length_mm:g} mm robot (robot_length_mm)")
    if network.pipe_inner_radius_mm < params.sprocket_diameter_mm:
        raise ConfigError(
            f"network {network.name!r}: pipe inner radius "
            f"{network.pipe_inner_radius_mm:g} mm is smaller than the "
            f"{params.sprocket_diameter_mm:g} mm sprocket (sprocket_diameter_mm): the "
            "modules do not fit in the pipe")
    incline = steepest_incline_deg(network)
    needed = params.mass_kg * GRAVITY_M_S2 * math.sin(math.radians(incline)) \
        * params.sprocket_radius_m
    available = drive_torque_nm(params)
    if needed > 0.0 and available <= needed:
        raise ConfigError(
            f"network {network.name!r}: the drive cannot hold the robot on its steepest "
            f"section ({incline:.0f} deg): {available:.3g} N m at the sprockets (motor "
            f"stall torque through worm_ratio and differential_ratio, less "
            f"worm_friction_nm) against {needed:.3g} N m needed")
