"""What a report records about how it was made: the full parameter set, the parameters
that differ from ``sim_plant/params.py``'s defaults (from ``--param``, ``Scenario(params=)``
or a network's ``[robot]`` table alike), the tool version and the DBC's SHA-256."""

from __future__ import annotations

import dataclasses
import hashlib
from functools import cache
from importlib import metadata
from pathlib import Path
from typing import Any

from hil.analysis.reports import Provenance
from sim_plant.params import PAPER_ROBOT, RobotParams


@cache
def tool_version() -> str:
    """The installed inpipe distribution's version."""
    try:
        return metadata.version("inpipe")
    except metadata.PackageNotFoundError:
        return "unknown"


@cache
def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, hex (cached per process: the DBC does not change)."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def changed_params(params: RobotParams, defaults: RobotParams = PAPER_ROBOT) -> dict[str, Any]:
    """The parameters whose values differ from ``defaults``."""
    base = dataclasses.asdict(defaults)
    return {name: value for name, value in dataclasses.asdict(params).items()
            if value != base[name]}


def report_provenance(params: RobotParams, dbc_path: Path) -> Provenance:
    """The report's ``robot_overrides``, ``params``, ``tool_version`` and ``dbc_sha256``."""
    return Provenance(robot_overrides=changed_params(params),
                      params=dataclasses.asdict(params), tool_version=tool_version(),
                      dbc_sha256=file_sha256(Path(dbc_path)))
