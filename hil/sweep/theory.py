"""Theory the study plots draw over the runs: Kim's track speeds in a bend and the
traction limit of the vertical climb.

Traction limit, from the plant's own equations (sim_plant/geometry.py, drivetrain.py):
in straight vertical pipe the weight has no component across the pipe and no module
meets a curving wall, so every module is compressed by the preload and presses on the
wall with ``N = k * preload`` (k = module_stiffness_n_per_mm). A track's tractive force
is ``mu N phi(s)`` with the Janosi-Hanamoto curve ``phi(s) = 1 - (1 - exp(-x)) / x``,
``x = |s| / (K/L)``, which rises towards 1 as the slip grows (0.997 at s = 1, a track
spinning on a wall that does not move); rolling resistance takes
``c_rr N tanh(v / v_roll)`` per module, in full once the body moves faster than
v_roll = 0.5 mm/s. Climbing at a steady speed needs
``3 mu N phi(s) = m g + 3 c_rr N``, which has a solution only while

    N > m g / (3 (mu - c_rr)),   i.e.   preload > m g / (3 k (mu - c_rr))   (climb limit);

above it the climb's slip is the ``s`` that solves the balance (0.55 % for the paper
robot). Below ``preload < m g / (3 k mu)`` (slide limit) even spinning tracks cannot
carry the weight and the robot slides back. In between, the spinning tracks hold the
weight but not the rolling resistance at speed: the body creeps at a fraction of
v_roll while the tracks spin (slip about 1), and never arrives: it stalls.
"""

from __future__ import annotations

import math

from sim_plant.drivetrain import traction
from sim_plant.geometry import GeometryModel
from sim_plant.network import load_network
from sim_plant.params import GRAVITY_M_S2, TRACKS, RobotParams


def climb_normal_force_n(params: RobotParams) -> float:
    """Normal force of one module in straight vertical pipe, as the plant computes it
    (the smallest of the three, halfway up the ``vertical`` network)."""
    network = load_network("vertical")
    geo = GeometryModel(params, network, 0.0).at(network.length_mm / 2.0)
    return min(geo.normal_force_n)


def climb_preload_limit_mm(params: RobotParams, friction: float) -> float:
    """The smallest spring preload that climbs at wall friction ``friction`` (inf when
    friction does not exceed the rolling resistance)."""
    margin = friction - params.rolling_resistance
    if margin <= 0.0:
        return math.inf
    n_tracks = len(TRACKS)
    return params.mass_kg * GRAVITY_M_S2 / (n_tracks * params.module_stiffness_n_per_mm
                                            * margin)


def climb_preload_slide_mm(params: RobotParams, friction: float) -> float:
    """The preload below which the robot slides back at wall friction ``friction``."""
    if friction <= 0.0:
        return math.inf
    return params.mass_kg * GRAVITY_M_S2 / (len(TRACKS) * params.module_stiffness_n_per_mm
                                            * friction)


def climb_friction_limit(params: RobotParams) -> float:
    """The smallest wall friction that climbs with ``params``'s preload."""
    normal = climb_normal_force_n(params)
    if normal <= 0.0:
        return math.inf
    return params.mass_kg * GRAVITY_M_S2 / (len(TRACKS) * normal) + params.rolling_resistance


def climb_slip(params: RobotParams) -> float | None:
    """The steady slip of the vertical climb, or None where the robot cannot climb."""
    normal = climb_normal_force_n(params)
    n_tracks = len(TRACKS)
    grip = n_tracks * params.wall_friction * normal
    if grip <= 0.0:
        return None
    need = (params.mass_kg * GRAVITY_M_S2 + n_tracks * params.rolling_resistance * normal) \
        / grip
    if need >= 1.0:
        return None
    lo, hi = 0.0, 1.0
    if traction(hi, params.traction_slip_scale)[0] < need:
        return None  # needs more than 100 % slip: the body does not move up
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if traction(mid, params.traction_slip_scale)[0] < need:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
