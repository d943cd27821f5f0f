"""What the export hands the FMU's slave: one JSON resource beside the embedded network.

The slave runs the plant of the installed inpipe, so the file also carries a fingerprint
of the plant's source: an FMU refuses to start on an installation whose plant differs
from the one it was exported from (it would not give the exported numbers).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from inpipe.errors import ConfigError
from sim_plant import RobotParams

#: The resource file's name inside the FMU's ``resources/`` folder, and its format.
CONFIG_NAME = "inpipe-plant.json"
NETWORK_NAME = "network.toml"
FORMAT = 1

_ROOT = Path(__file__).resolve().parents[2]
#: The sources whose behaviour an FMU's numbers depend on (the slave imports them).
_PLANT_SOURCES = ("sim_plant/*.py", "sim_plant/*.pxd", "hil/fmu/*.py", "hil/plant_setup.py",
                  "hil/overrides.py")


def plant_fingerprint() -> str:
    """SHA-256 over the plant's source files (names and bytes), in name order."""
    digest = hashlib.sha256()
    for pattern in _PLANT_SOURCES:
        for path in sorted(_ROOT.glob(pattern)):
            digest.update(path.relative_to(_ROOT).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class FmuConfig:
    """The exported plant: its parameters (the network's overrides applied), orientation
    [deg], differential, noise seed and the control period [s] (the DBC's, at export)."""

    params: RobotParams
    orientation_deg: float
    differential: str
    seed: int
    control_period_s: float
    network_name: str
    fingerprint: str

    def write(self, folder: Path) -> Path:
        data: dict[str, Any] = dataclasses.asdict(self)
        data["format"] = FORMAT
        path = folder / CONFIG_NAME
        path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        return path

    @classmethod
    def read(cls, folder: Path) -> FmuConfig:
        """The configuration in ``folder``; a :class:`ConfigError` if it is not this
        inpipe's format or the installed plant is not the exported one."""
        path = folder / CONFIG_NAME
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            fmt = data.pop("format", None)
            if fmt != FORMAT:
                raise ConfigError(f"{path}: resource format {fmt} is not {FORMAT}: "
                                  "re-export the FMU with this inpipe")
            data["params"] = RobotParams(**data["params"]).validate()
            config = cls(**data)
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise ConfigError(f"{path}: not an inpipe FMU resource ({err})") from None
        if config.fingerprint != plant_fingerprint():
            raise ConfigError("this FMU was exported from another version of inpipe's plant "
                              "than the one installed here: re-export it (inpipe "
                              "export-fmu) or install the inpipe it was made with")
        return config
