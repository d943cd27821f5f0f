"""Robot parameters a network file asks for (its optional ``[robot]`` table).

A scenario such as ``paper-weak-preload`` is a pipe *and* a robot set-up (too little
spring preload). The network file names the parameters it changes; they replace the
defaults of ``sim_plant/params.py``, but a value the caller changed explicitly
(``--param`` on the command line, or ``Scenario(params=...)``) wins: a network's
parameter applies only where the given parameters still hold the default.
"""

from __future__ import annotations

from sim_plant.network import Network
from sim_plant.params import PAPER_ROBOT, RobotParams


def apply_network_overrides(params: RobotParams, network: Network,
                            defaults: RobotParams = PAPER_ROBOT) -> RobotParams:
    """``params`` with the network's ``[robot]`` values where ``params`` is at default."""
    changes = {
        name: value for name, value in network.robot_overrides.items()
        if getattr(params, name) == getattr(defaults, name)
    }
    if not changes:
        return params
    return params.with_overrides({k: repr(v) for k, v in changes.items()})

