"""Build the FMU (``inpipe export-fmu``) with pythonfmu's builder.

The FMU holds pythonfmu's binaries and runtime, this package's slave module
(:mod:`hil.fmu.inpipe_plant`), the network file and the exported set-up
(:mod:`hil.fmu.config`); the plant itself is the importing machine's installed inpipe
(docs/fmu.md says why). The set-up is checked by building its plant first, so a bad
network, parameter or orientation is a one-line error before anything is written, and the
FMU appears whole or not at all.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.fmu.config import NETWORK_NAME, FmuConfig, plant_fingerprint
from hil.outputs import AtomicFile
from hil.plant_setup import build_plant
from inpipe.errors import ConfigError
from sim_plant import RobotParams, load_network
from sim_plant.network import resolve_network_path

#: The slave module the FMU carries (its class name is the FMU's model identifier).
SLAVE_SOURCE = Path(__file__).resolve().with_name("inpipe_plant.py")


@dataclass(frozen=True)
class PlantSetup:
    """What the FMU's plant is: as a scenario gives it (network name or file)."""

    network: str | Path
    params: RobotParams
    orientation_deg: float
    differential: str
    seed: int
    control_period_s: float


def export_fmu(setup: PlantSetup, out: Path) -> Path:
    """Write the FMU of ``setup`` to ``out`` (replacing it only once complete)."""
    try:
        from pythonfmu import FmuBuilder
    except ImportError:
        raise ConfigError("export-fmu needs pythonfmu: pip install 'inpipe[fmu]'") from None
    if out.suffix != ".fmu":
        raise ConfigError(f"{out}: an FMU's file name ends in .fmu")
    network_file = resolve_network_path(setup.network)
    network = load_network(network_file)
    plant = build_plant(network, setup.params, setup.orientation_deg, setup.differential,
                        setup.seed)
    target = AtomicFile(out, "FMU")
    try:
        with tempfile.TemporaryDirectory(prefix="inpipe-fmu-") as tmp:
            staging = Path(tmp)
            shutil.copyfile(network_file, staging / NETWORK_NAME)
            config = FmuConfig(params=plant.params, orientation_deg=setup.orientation_deg,
                               differential=setup.differential, seed=setup.seed,
                               control_period_s=setup.control_period_s,
                               network_name=network.name, fingerprint=plant_fingerprint())
            resources = [config.write(staging), staging / NETWORK_NAME]
            built = _build(FmuBuilder, staging / "build", resources)
            shutil.copyfile(built, target.tmp)
    except BaseException:
        target.discard()
        raise
    target.commit()
    return out


def _build(builder: Any, folder: Path, resources: list[Path]) -> Path:
    """pythonfmu's build, leaving ``sys.path`` and ``sys.modules`` as they were (its
    builder puts the slave's folder on the path and imports the slave as a top-level
    module)."""
    path, modules = list(sys.path), set(sys.modules)
    try:
        built: Path = builder.build_FMU(SLAVE_SOURCE, dest=folder, project_files=resources,
                                        canGetAndSetFMUstate=True)
    finally:
        sys.path[:] = path
        for name in set(sys.modules) - modules:
            if name == SLAVE_SOURCE.stem:
                del sys.modules[name]
    return built
