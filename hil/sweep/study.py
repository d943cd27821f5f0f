"""A study: the base inputs of ``inpipe run``, the axes to vary and how to sample them.

A study is a built-in name (:data:`BUILTIN_STUDIES`) or a TOML file::

    name = "preload-vs-friction"
    metrics = ["traverse_time_s", "derived.max_abs_slip"]   # optional: what to summarise
    [base]                      # anything `inpipe run` takes, by option name without dashes
    network = "paper"
    seed = 1
    [axes]                      # the cross product is run, unless [sampling] says otherwise
    "param.spring_preload_mm" = { start = 0.4, stop = 2.0, num = 9 }
    "param.wall_friction" = [0.2, 0.3, 0.4, 0.5, 0.6]
    orientation = { start = 0, stop = 120, step = 5 }
    [sampling]                  # optional: method = "grid" (default) | "random" | "sobol" |
    method = "morris"           # "morris"; n samples (random), base samples (sobol) or
    n = 10                      # trajectories (morris); seed; num_levels (morris)

Inputs are the options of ``inpipe run`` without dashes: ``network``, ``orientation``,
``differential``, ``seed``, ``faults``, ``no_odometer`` and ``param.NAME`` for any field
of ``sim_plant/params.py``. Everything here is checked before a case runs; a bad study is
a one-line :class:`~inpipe.errors.ConfigError`.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from hil.faults.plan import BUILTIN_PLANS
from inpipe.errors import ConfigError
from sim_plant import DIFFERENTIALS, PAPER_ROBOT
from sim_plant.network import NETWORKS_DIR

Value = str | int | float | bool | None

#: The run inputs a study may set, with their defaults (those of ``inpipe run``).
RUN_DEFAULTS: dict[str, Value] = {
    "network": "paper",
    "orientation": 0.0,
    "differential": "three_output",
    "seed": 1,
    "faults": None,
    "no_odometer": False,
}
#: Options of ``inpipe run`` that are not case inputs (every case has its own virtual
#: bus and writes no files of its own).
NOT_INPUTS = ("log", "json", "plot", "interface", "channel", "bitrate", "quiet", "q",
              "allow_transmit")
PARAM_PREFIX = "param."
SAMPLING_METHODS = ("grid", "random", "sobol", "morris")
_PARAM_TYPES = {f.name: type(getattr(PAPER_ROBOT, f.name)) for f in fields(PAPER_ROBOT)}


@dataclass(frozen=True)
class Axis:
    """One varied input. ``values`` for a grid; ``bounds`` (low, high) for the random,
    Sobol and Morris samplers."""

    name: str
    values: tuple[Value, ...] = ()
    bounds: tuple[float, float] | None = None

    @property
    def numeric(self) -> bool:
        return self.bounds is not None or all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)


@dataclass(frozen=True)
class Sampling:
    method: str = "grid"
    n: int | None = None  # random: samples; sobol: base samples; morris: trajectories
    seed: int = 1
    num_levels: int = 4  # morris grid levels


@dataclass(frozen=True)
class Study:
    name: str
    base: dict[str, Value] = field(default_factory=dict)
    axes: tuple[Axis, ...] = ()
    sampling: Sampling = Sampling()
    metrics: tuple[str, ...] = ()
    description: str = ""
    #: Folder that relative file paths in the study are taken from.
    root: Path = Path(".")

    def axis(self, name: str) -> Axis | None:
        return next((a for a in self.axes if a.name == name), None)


# -- inputs --------------------------------------------------------------------------


def input_name(raw: str) -> str:
    """The canonical name of an input (dashes become underscores), checked."""
    name = raw.strip().replace("-", "_") if not raw.startswith(PARAM_PREFIX) else raw.strip()
    if name.startswith(PARAM_PREFIX):
        param = name[len(PARAM_PREFIX):]
        if param not in _PARAM_TYPES:
            raise ConfigError(f"unknown parameter {param!r} in input {raw!r} "
                              "(see sim_plant/params.py)")
        return name
    if name in RUN_DEFAULTS:
        return name
    if name in NOT_INPUTS:
        raise ConfigError(f"{raw!r} is not a case input (every case runs on its own "
                          "virtual bus and writes no files)")
    raise ConfigError(f"unknown input {raw!r} (inputs: {', '.join(RUN_DEFAULTS)}, "
                      "param.NAME)")


def coerce(name: str, value: Any, root: Path = Path(".")) -> Value:
    """``value`` as input ``name`` takes it (a number for ``param.*``, an int seed, ...),
    checked; file paths made absolute (from ``root``) so that any worker finds them."""
    def bad(why: str) -> ConfigError:
        return ConfigError(f"input {name}: {value!r} {why}")

    if isinstance(value, bool) and name != "no_odometer":
        raise bad("is not a number or name")
    if name.startswith(PARAM_PREFIX):
        param = name[len(PARAM_PREFIX):]
        number = _number(value, bad)
        out = round(number) if _PARAM_TYPES[param] is int else number
        PAPER_ROBOT.with_overrides({param: repr(out)})  # the parameter's own range
        return out
    convert = _COERCE.get(name)
    if convert is None:
        raise bad("is not an input")  # input_name() has already refused it
    return convert(value, root, bad)


_Bad = Callable[[str], ConfigError]


def _orientation(value: Any, root: Path, bad: _Bad) -> Value:
    return _number(value, bad)


def _seed(value: Any, root: Path, bad: _Bad) -> Value:
    number = _number(value, bad)
    if number < 0 or number != int(number):
        raise bad("is not a seed (an integer >= 0)")
    return int(number)


def _no_odometer(value: Any, root: Path, bad: _Bad) -> Value:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "false"):
        return value.lower() == "true"
    raise bad("is not true or false")


def _differential(value: Any, root: Path, bad: _Bad) -> Value:
    if value not in DIFFERENTIALS:
        raise bad(f"is not a differential ({', '.join(DIFFERENTIALS)})")
    return str(value)


def _faults(value: Any, root: Path, bad: _Bad) -> Value:
    if value is None or (isinstance(value, str) and value in BUILTIN_PLANS):
        return value
    return _file(value, root, bad, "a built-in fault plan "
                 f"({', '.join(BUILTIN_PLANS)}) or a plan file")


def _network(value: Any, root: Path, bad: _Bad) -> Value:
    if isinstance(value, str) and (NETWORKS_DIR / f"{value}.toml").is_file():
        return value
    return _file(value, root, bad, "a built-in network or a network file")


_COERCE: dict[str, Callable[[Any, Path, _Bad], Value]] = {
    "orientation": _orientation, "seed": _seed, "no_odometer": _no_odometer,
    "differential": _differential, "faults": _faults, "network": _network}


def _number(value: Any, bad: Any) -> float:
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise bad("is not a number") from None
    if not isinstance(value, int | float) or not math.isfinite(value):
        raise bad("is not a finite number")
    return float(value)


def _file(value: Any, root: Path, bad: Any, what: str) -> str:
    if not isinstance(value, str) or not value:
        raise bad(f"is not {what}")
    path = Path(value)
    path = path if path.is_absolute() else (root / path)
    if not path.is_file():
        raise bad(f"is not {what} (no file {path})")
    return str(path.resolve())


def parse_value(text: str) -> Value:
    """A command-line value: a number when it reads as one, else the text."""
    text = text.strip()
    try:
        number = float(text)
    except ValueError:
        return text
    return int(number) if number.is_integer() and "." not in text and "e" not in \
        text.lower() else number


# -- axes ----------------------------------------------------------------------------


def axis_from_spec(name: str, spec: Any, method: str, root: Path = Path(".")) -> Axis:
    """An axis from its TOML form: a list of values, or a table ``{start, stop, num}``,
    ``{start, stop, step}`` (grid) or ``{start, stop}`` (bounds of the samplers)."""
    name = input_name(name)
    if isinstance(spec, list):
        if method != "grid":
            raise ConfigError(f"axis {name}: sampling {method!r} takes bounds "
                              "{start, stop}, not a list")
        if not spec:
            raise ConfigError(f"axis {name}: no values")
        return Axis(name, tuple(coerce(name, v, root) for v in spec))
    if not isinstance(spec, Mapping):
        raise ConfigError(f"axis {name}: expected a list of values or a table "
                          "{start, stop, num | step}")
    return _range_axis(name, spec, method, root)


def _range_axis(name: str, spec: Mapping[str, Any], method: str, root: Path) -> Axis:
    unknown = set(spec) - {"start", "stop", "num", "step"}
    if unknown:
        raise ConfigError(f"axis {name}: unknown key {sorted(unknown)[0]!r} "
                          "(start, stop, num, step)")
    if "start" not in spec or "stop" not in spec:
        raise ConfigError(f"axis {name}: a range needs start and stop")
    start = _number(spec["start"], lambda why: ConfigError(f"axis {name}: start {why}"))
    stop = _number(spec["stop"], lambda why: ConfigError(f"axis {name}: stop {why}"))
    if name in ("network", "differential", "faults", "no_odometer"):
        raise ConfigError(f"axis {name}: not a numeric input, give a list of values")
    if method != "grid":
        if "num" in spec or "step" in spec:
            raise ConfigError(f"axis {name}: sampling {method!r} takes only start and stop")
        if not stop > start:
            raise ConfigError(f"axis {name}: stop must be above start")
        return Axis(name, bounds=(start, stop))
    return Axis(name, tuple(coerce(name, v, root) for v in _grid(name, start, stop, spec)))


def _grid(name: str, start: float, stop: float, spec: Mapping[str, Any]) -> list[float]:
    if ("num" in spec) == ("step" in spec):
        raise ConfigError(f"axis {name}: a grid range needs exactly one of num and step")
    if "num" in spec:
        num = spec["num"]
        if isinstance(num, bool) or not isinstance(num, int) or num < 1:
            raise ConfigError(f"axis {name}: num must be an integer >= 1")
        if num == 1:
            return [start]
        return [start + (stop - start) * i / (num - 1) for i in range(num)]
    step = _number(spec["step"], lambda why: ConfigError(f"axis {name}: step {why}"))
    if step <= 0 or stop < start:
        raise ConfigError(f"axis {name}: a step range needs step > 0 and stop >= start")
    count = math.floor((stop - start) / step + 1e-9) + 1
    return [round(start + i * step, 12) for i in range(count)]


def axis_from_cli(text: str, method: str) -> Axis:
    """``--axis NAME=V1,V2,...`` (values), ``NAME=START:STOP:NUM`` (a grid of NUM) or
    ``NAME=START:STOP`` (bounds, for the samplers)."""
    name, sep, rest = text.partition("=")
    if not sep or not name.strip() or not rest.strip():
        raise ConfigError(f"--axis {text!r}: expected NAME=VALUES")
    name = name.strip()
    parts = rest.split(":")
    if len(parts) == 1:
        return axis_from_spec(name, [parse_value(v) for v in rest.split(",")], method, Path())
    if len(parts) == 2:
        return axis_from_spec(name, {"start": parts[0], "stop": parts[1]}, method, Path())
    if len(parts) == 3:
        try:
            num = int(parts[2])
        except ValueError:
            raise ConfigError(f"--axis {text!r}: NUM must be an integer") from None
        return axis_from_spec(name, {"start": parts[0], "stop": parts[1], "num": num},
                              method, Path())
    raise ConfigError(f"--axis {text!r}: expected V1,V2,... or START:STOP[:NUM]")


# -- studies -------------------------------------------------------------------------


def study_from_mapping(data: Mapping[str, Any], source: str, root: Path) -> Study:
    """A study from its parsed TOML; ``source`` names it in errors."""
    try:
        return _study_from_mapping(data, root)
    except ConfigError as err:
        raise ConfigError(f"{source}: {err}") from None


def _study_from_mapping(data: Mapping[str, Any], root: Path) -> Study:
    unknown = set(data) - {"name", "description", "metrics", "base", "axes", "sampling"}
    if unknown:
        raise ConfigError(f"unknown key {sorted(unknown)[0]!r} (name, description, metrics, "
                          "base, axes, sampling)")
    name = data.get("name")
    if not isinstance(name, str) or not name.strip():
        raise ConfigError("name: a study needs a name (a string)")
    sampling = _sampling(data.get("sampling", {}))
    base_table = data.get("base", {})
    axes_table = data.get("axes", {})
    for key, table in (("base", base_table), ("axes", axes_table)):
        if not isinstance(table, Mapping):
            raise ConfigError(f"[{key}] must be a table")
    base = {input_name(k): coerce(input_name(k), v, root) for k, v in base_table.items()}
    axes = tuple(axis_from_spec(k, v, sampling.method, root) for k, v in axes_table.items())
    metrics = data.get("metrics", [])
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise ConfigError("metrics: expected a list of column names")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ConfigError("description: expected a string")
    return check_study(Study(name.strip(), base, axes, sampling, tuple(metrics),
                             description, root))


def _sampling(table: Any) -> Sampling:
    if not isinstance(table, Mapping):
        raise ConfigError("[sampling] must be a table")
    unknown = set(table) - {"method", "n", "seed", "num_levels"}
    if unknown:
        raise ConfigError(f"sampling: unknown key {sorted(unknown)[0]!r} "
                          "(method, n, seed, num_levels)")
    method = table.get("method", "grid")
    if method not in SAMPLING_METHODS:
        raise ConfigError(f"sampling: method {method!r} is not one of "
                          f"{', '.join(SAMPLING_METHODS)}")
    values: dict[str, int] = {}
    for key, low in (("n", 1), ("seed", 0), ("num_levels", 2)):
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ConfigError(f"sampling: {key} must be an integer >= {low}")
            values[key] = v
    if method != "grid" and "n" not in values:
        raise ConfigError(f"sampling: method {method!r} needs n")
    return Sampling(method, values.get("n"), values.get("seed", 1),
                    values.get("num_levels", 4))


def check_study(study: Study) -> Study:
    names = [a.name for a in study.axes]
    if len(set(names)) != len(names):
        raise ConfigError("an axis is given twice")
    if study.sampling.method != "grid":
        if not study.axes:
            raise ConfigError(f"sampling {study.sampling.method!r} needs at least one axis")
        for axis in study.axes:
            if axis.bounds is None:
                raise ConfigError(f"axis {axis.name}: sampling {study.sampling.method!r} "
                                  "takes bounds {start, stop}")
    return study


def load_study(name_or_path: str) -> Study:
    """A built-in study by name, or a study TOML file."""
    from hil.sweep.builtin import BUILTIN_STUDIES

    if name_or_path in BUILTIN_STUDIES:
        return BUILTIN_STUDIES[name_or_path]()
    path = Path(name_or_path)
    if not path.is_file():
        raise ConfigError(f"{name_or_path}: neither a built-in study "
                          f"({', '.join(BUILTIN_STUDIES)}) nor a study file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a UTF-8 text file") from None
    return study_from_mapping(data, str(path), path.resolve().parent)


def with_cli(study: Study, axes: Sequence[str], sets: Sequence[str],
             samples: int | None = None) -> Study:
    """``study`` with ``--axis`` (replacing an axis of that name, or adding one),
    ``--set`` (a base input; it also takes the input off the axes) and ``--samples``
    (the sampler's n)."""
    if samples is not None:
        if study.sampling.method == "grid":
            raise ConfigError("--samples: the study is a grid (it has no [sampling] n)")
        study = dataclasses.replace(study, sampling=dataclasses.replace(study.sampling,
                                                                         n=samples))
    base = dict(study.base)
    new_axes = list(study.axes)
    for text in sets:
        name, sep, value = text.partition("=")
        if not sep or not name.strip():
            raise ConfigError(f"--set {text!r}: expected NAME=VALUE")
        key = input_name(name.strip())
        base[key] = coerce(key, parse_value(value), Path())
        new_axes = [a for a in new_axes if a.name != key]
    for text in axes:
        axis = axis_from_cli(text, study.sampling.method)
        new_axes = [a for a in new_axes if a.name != axis.name] + [axis]
        base.pop(axis.name, None)
    return check_study(dataclasses.replace(study, base=base, axes=tuple(new_axes)))
