"""Plant simulator: motor, worm gear, differential, tracks, springs, pipe network.

Knows nothing about CAN: inputs are :class:`DriveInput`, outputs
:class:`SensorReadings` and (simulation only) :class:`Truth`.
"""

from sim_plant.drivetrain import DIFFERENTIALS
from sim_plant.network import Network, load_network
from sim_plant.params import PAPER_ROBOT, TRACKS, RobotParams
from sim_plant.plant import DriveInput, Plant, Truth
from sim_plant.sensors import SensorReadings

__all__ = [
    "DIFFERENTIALS",
    "PAPER_ROBOT",
    "TRACKS",
    "DriveInput",
    "Network",
    "Plant",
    "RobotParams",
    "SensorReadings",
    "Truth",
    "load_network",
]
