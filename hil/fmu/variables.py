"""The FMU's variables: the outputs read from the plant each communication point, the
robot parameters as start parameters, and the units of both (FMI 2.0 ``UnitDefinitions``).
"""

from __future__ import annotations

import inspect
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any, NamedTuple

import sim_plant.params
from sim_plant import RobotParams, SensorReadings, Truth
from sim_plant.params import TRACKS

#: Unit name -> (SI base-unit exponents, factor) as FMI 2.0's ``<BaseUnit>`` states it:
#: a value in the unit times ``factor`` is the value in the base units.
UNITS: dict[str, tuple[dict[str, int], float]] = {
    "1": ({}, 1.0),
    "s": ({"s": 1}, 1.0),
    "mm": ({"m": 1}, 1e-3),
    "mm/s": ({"m": 1, "s": -1}, 1e-3),
    "m/s2": ({"m": 1, "s": -2}, 1.0),
    "kg": ({"kg": 1}, 1.0),
    "kg.m2": ({"kg": 1, "m": 2}, 1.0),
    "N/mm": ({"kg": 1, "s": -2}, 1e3),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, 1.0),
    "N.m.s": ({"kg": 1, "m": 2, "s": -1}, 1.0),
    "N.m/A": ({"kg": 1, "m": 2, "s": -2, "A": -1}, 1.0),
    "A": ({"A": 1}, 1.0),
    "V": ({"kg": 1, "m": 2, "s": -3, "A": -1}, 1.0),
    "Ohm": ({"kg": 1, "m": 2, "s": -3, "A": -2}, 1.0),
    "H": ({"kg": 1, "m": 2, "s": -2, "A": -2}, 1.0),
    "deg": ({"rad": 1}, math.pi / 180.0),
    "rad/s": ({"rad": 1, "s": -1}, 1.0),
    "rpm": ({"rad": 1, "s": -1}, 2.0 * math.pi / 60.0),
    "1/rev": ({"rad": -1}, 1.0 / (2.0 * math.pi)),
}

#: Field-name suffix (params.py's naming rule: units in the names) -> unit, longest first.
_SUFFIX_UNITS = (
    ("_n_per_mm", "N/mm"), ("_nm_per_a", "N.m/A"), ("_kg_m2", "kg.m2"), ("_nm_s", "N.m.s"),
    ("_mm_s", "mm/s"), ("_rad_s", "rad/s"), ("_m_s2", "m/s2"), ("_nm", "N.m"), ("_mm", "mm"),
    ("_kg", "kg"), ("_rpm", "rpm"), ("_ohm", "Ohm"), ("_deg", "deg"), ("_cpr", "1/rev"),
    ("_v", "V"), ("_h", "H"), ("_a", "A"), ("_s", "s"),
)
#: The parameters without a unit in their name: ratios, coefficients, fractions, counts.
DIMENSIONLESS = frozenset({
    "differential_ratio", "wall_friction", "traction_slip_scale", "rolling_resistance",
    "worm_ratio", "odometer_scale_error", "odometer_slip", "odometer_slip_noise",
    "substeps_per_period", "transient_refinement", "transient_slip_change",
})


def param_unit(name: str) -> str:
    """The unit of robot parameter ``name``, from its name's suffix; a ``KeyError`` for a
    name with neither a known suffix nor a place in :data:`DIMENSIONLESS`."""
    for suffix, unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            return unit
    if name in DIMENSIONLESS:
        return "1"
    raise KeyError(f"robot parameter {name}: no unit known (add it to hil/fmu/variables.py)")


_FIELD = re.compile(r"^    (\w+): (?:int|float) = [^#]*(?:#\s*(.*))?$")
_DOC = re.compile(r"^    #: ?(.*)$")


def param_descriptions() -> dict[str, str]:
    """Each robot parameter's description: its ``#:`` comment lines and its trailing
    comment in sim_plant/params.py (the one place they are written), else its name in
    words."""
    out: dict[str, str] = {}
    doc: list[str] = []
    for line in inspect.getsource(sim_plant.params.RobotParams).splitlines():
        if (m := _DOC.match(line)) is not None:
            doc.append(m.group(1).strip())
            continue
        if (m := _FIELD.match(line)) is not None:
            text = " ".join([*doc, m.group(2) or ""]).strip()
            out[m.group(1)] = text or _spelled(m.group(1))
        doc = []
    for f in fields(RobotParams):
        out.setdefault(f.name, _spelled(f.name))
    return out


def _spelled(name: str) -> str:
    """A parameter without a comment: its name in words, the unit suffix left to the
    variable's unit (``motor_inertia_kg_m2``: "motor inertia (sim_plant/params.py)")."""
    for suffix, _unit in _SUFFIX_UNITS:
        if name.endswith(suffix):
            name = name[: -len(suffix)]
            break
    return f"{name.replace('_', ' ')} (sim_plant/params.py)"


class Sample(NamedTuple):
    """What the plant shows at one communication point (one ``sense()`` each)."""

    readings: SensorReadings
    truth: Truth
    odometer_count: int
    finished: bool


@dataclass(frozen=True)
class Output:
    """One output variable: FMI type ("Real", "Integer", "Boolean"), unit (Real only)."""

    name: str
    kind: str
    unit: str | None
    description: str
    value: Callable[[Sample], float | int | bool]


def _pick(i: int, get: Callable[[Sample], tuple[Any, ...]]) -> Callable[[Sample], Any]:
    """The ``i``-th value of the tuple ``get`` takes from a sample."""
    return lambda s: get(s)[i]


def _track_outputs() -> list[Output]:
    out = []
    for i, t in enumerate(TRACKS):
        out += [
            Output(f"track.{t}.count", "Integer", None,
                   f"track {t}'s sprocket encoder, unwrapped counts "
                   "(sprocket_encoder_cpr per revolution)",
                   _pick(i, lambda s: s.readings.sprocket_counts)),
            Output(f"track.{t}.speed", "Real", "mm/s",
                   f"track {t}'s speed at the sprocket's rim (the model's, not from the "
                   "encoder)", _pick(i, lambda s: s.truth.track_speed_mm_s)),
        ]
    return out


def _vector_outputs(prefix: str, what: str, unit: str,
                    pick: Callable[[SensorReadings], tuple[float, float, float]]
                    ) -> list[Output]:
    axes = {"x": "forward", "y": "towards track A", "z": "x cross y"}
    return [Output(f"{prefix}.{axis}", "Real", unit, f"{what}, body {axis} ({where}), "
                   "with noise and bias", _pick(i, lambda s: pick(s.readings)))
            for i, (axis, where) in enumerate(axes.items())]


def _output_table() -> tuple[Output, ...]:
    per_track = [
        Output(f"spring.{t}.compression", "Real", "mm",
               f"track {t}'s module compression as its sensor reads it (with noise)",
               _pick(i, lambda s: s.readings.compression_mm)) for i, t in enumerate(TRACKS)]
    slips = [Output(f"truth.slip.{t}", "Real", "1",
                    f"track {t}'s true slip (track - wall speed) / |track speed|",
                    _pick(i, lambda s: s.truth.slip)) for i, t in enumerate(TRACKS)]
    return (
        Output("shaft.count", "Integer", None,
               "input-shaft encoder, unwrapped counts (shaft_encoder_cpr per revolution)",
               lambda s: s.readings.shaft_count),
        Output("shaft.speed", "Real", "rpm",
               "input-shaft speed (the model's, not from the encoder)",
               lambda s: s.truth.shaft_speed_rpm),
        *_track_outputs(),
        Output("motor.current", "Real", "A", "motor current as its sensor reads it "
               "(with noise)", lambda s: s.readings.motor_current_a),
        *_vector_outputs("imu.gyro", "turn rate", "rad/s", lambda r: r.gyro_rad_s),
        *_vector_outputs("imu.accel", "specific force", "m/s2", lambda r: r.accel_m_s2),
        *per_track,
        Output("odometer.count", "Integer", None,
               "odometer (idler) wheel encoder, unwrapped counts "
               "(odometer_encoder_cpr per revolution)", lambda s: s.odometer_count),
        Output("truth.position", "Real", "mm", "true position of the robot's centre "
               "along the network's centre line (evaluation only)",
               lambda s: s.truth.position_mm),
        Output("truth.speed", "Real", "mm/s", "true speed of the robot's centre along the "
               "centre line (evaluation only)", lambda s: s.truth.speed_mm_s),
        Output("truth.segment", "Integer", None, "index of the network segment the "
               "robot's centre is in, from 0 (evaluation only)", lambda s: s.truth.segment),
        *slips,
        Output("truth.current", "Real", "A", "true motor current (evaluation only)",
               lambda s: s.truth.current_a),
        Output("truth.finished", "Boolean", None, "the robot's centre has reached L_R / 2 "
               "before the network's end: further steps are refused",
               lambda s: s.finished),
    )


#: Every output, in the order of the model description.
OUTPUTS = _output_table()
