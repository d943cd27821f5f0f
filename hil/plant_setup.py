"""The seeded plant of a scenario, built without any bus: what ``prepare_run`` (a run over
CAN) and the FMU (``hil/fmu``, no CAN) both start from.

Imports only ``sim_plant`` and ``hil.overrides``: the FMU's slave runs it inside another
tool's process, where nothing about CAN is wanted.
"""

from __future__ import annotations

import math

import numpy as np

from hil.overrides import apply_network_overrides
from inpipe.errors import ConfigError
from sim_plant import DIFFERENTIALS, Plant, RobotParams
from sim_plant.network import Network


def check_plant_options(orientation_deg: float, differential: str) -> None:
    """A :class:`ConfigError` for an unknown differential or a non-finite orientation."""
    if differential not in DIFFERENTIALS:
        raise ConfigError(f"unknown differential {differential!r} "
                          f"(choose from {', '.join(DIFFERENTIALS)})")
    if not math.isfinite(orientation_deg):
        raise ConfigError(f"orientation must be a finite angle in degrees, "
                          f"got {orientation_deg}")


def plant_params(params: RobotParams, network: Network) -> RobotParams:
    """``params`` with the network's ``[robot]`` values (where ``params`` is at default),
    validated."""
    return apply_network_overrides(params, network).validate()


def build_plant(network: Network, params: RobotParams, orientation_deg: float,
                differential: str, seed: int) -> Plant:
    """The plant at its start: the network's parameter overrides applied, its noise from
    ``numpy.random.default_rng(seed)``, the orientation taken modulo 360 degrees."""
    check_plant_options(orientation_deg, differential)
    return Plant(plant_params(params, network), network, orientation_deg % 360.0,
                 differential, np.random.default_rng(seed))
