"""Fault plans: what goes wrong, when and on which frames (TOML or built in by name).

A :class:`FaultPlan` is a list of :class:`FaultSpec`; the injector
(:mod:`hil.faults.injector`) applies it with a seeded RNG. Same seed, same plan: same faults.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from dbc import Codec
from firmware_model.config import FirmwareConfig
from inpipe.errors import ConfigError

KINDS = ("drop", "delay", "duplicate", "reorder", "bitflip", "freeze_counter",
         "freeze_value", "set_value", "offset_value", "replay", "silence", "babble", "fd",
         "stall")
#: Kinds after which the firmware is expected to stop (the campaign's "stop due").
STOPPING_KINDS = ("silence", "babble", "stall")
#: Kinds that act on no frame (the injector leaves every frame alone for them).
NON_FRAME_KINDS = ("babble", "stall")


@dataclass(frozen=True)
class FaultSpec:
    """One fault. It applies to frames whose ID is in ``ids``, sent or received between
    ``start_s`` and ``end_s`` of plan time, each with ``probability`` (silence and babble
    ignore the probability). ``stall`` is no frame fault: the firmware's control task
    does not run from ``start_s`` to ``end_s`` (a stopped or starved process; its
    frames are still received), as the lockstep driver models it. Empty ``ids`` means
    all frames of the robot's wire format:
    the simulation-only frames (DBC attribute ``SimOnly``: SIM_Sync, truth) are left
    alone unless ``sim_only`` is set, as they do not exist on the real robot's bus (a
    dropped SYNC stops the simulated clock itself, not a node)."""

    kind: str
    probability: float = 1.0
    start_s: float = 0.0
    end_s: float = math.inf
    ids: tuple[int, ...] = ()
    delay_s: float = 0.0  # delay: how long a frame is held
    replay_age: int = 5  # replay: resend the matching frame sent this many frames ago
    rate_hz: float = 0.0  # babble: frames per second
    babble_id: int = 0x000  # babble: the ID flooded (0 wins every arbitration)
    sim_only: bool = False  # with empty ids: hit the simulation-only frames too
    #: babble: flood for ``on_s``, pause for ``off_s``, and so on (0: continuous)
    on_s: float = 0.0
    off_s: float = 0.0
    #: freeze_value: the signals whose value freezes (counter and CRC stay live)
    signals: tuple[str, ...] = ()
    #: set_value: the signals and the physical values they are given; offset_value: the
    #: amounts added to them (counter and CRC stay live: a sensor reporting wrong values)
    values: tuple[tuple[str, float], ...] = ()
    #: replay: instead of the frame ``replay_age`` back, the last frame whose signal has
    #: this choice or value ("Request=ARM"): a stored frame, replayed after each match
    store_match: str = ""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r} (choose from {', '.join(KINDS)})")
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"{self.kind}: probability must be in [0, 1], got {self.probability}")
        self._check_times()
        self._check_kind_fields()

    def _check_times(self) -> None:
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0) or \
                not self.end_s > self.start_s:
            raise ValueError(f"{self.kind}: need 0 <= start_s < end_s")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise ValueError(f"{self.kind}: delay_s must be >= 0")
        if not (math.isfinite(self.on_s) and math.isfinite(self.off_s)) or \
                self.on_s < 0.0 or self.off_s < 0.0 or (self.off_s > 0.0) != (self.on_s > 0.0):
            raise ValueError(f"{self.kind}: on_s and off_s must both be > 0 (or both 0)")

    def _check_kind_fields(self) -> None:
        if self.replay_age < 1:
            raise ValueError(f"{self.kind}: replay_age must be >= 1")
        if not (math.isfinite(self.rate_hz) and 0.0 <= self.rate_hz <= 20_000.0):
            raise ValueError(f"{self.kind}: rate_hz must be in [0, 20000]")
        if self.kind == "babble" and self.rate_hz <= 0.0:
            raise ValueError("babble: rate_hz must be > 0")
        if not 0 <= self.babble_id <= 0x7FF or any(not 0 <= i <= 0x7FF for i in self.ids):
            raise ValueError(f"{self.kind}: IDs must be 11-bit (0..0x7FF)")
        if self.kind == "freeze_value" and not self.signals:
            raise ValueError("freeze_value: name the signals to freeze")
        if self.kind in ("set_value", "offset_value") and not self.values:
            raise ValueError(f"{self.kind}: give the signals' values (values = {{NAME = X}})")
        if any(not math.isfinite(v) for _, v in self.values):
            raise ValueError(f"{self.kind}: values must be finite numbers")
        if self.store_match and self.store_match.count("=") != 1:
            raise ValueError(f"{self.kind}: store_match must read SIGNAL=VALUE")

    def active(self, now: float) -> bool:
        return self.start_s <= now < self.end_s

    def matches(self, frame_id: int, sim_ids: frozenset[int] = frozenset()) -> bool:
        if self.ids:
            return frame_id in self.ids
        return self.sim_only or frame_id not in sim_ids


@dataclass(frozen=True)
class FaultPlan:
    name: str
    faults: tuple[FaultSpec, ...] = ()
    #: Whether the firmware must stop under this plan; None: any silence or babble.
    expect_stop: bool | None = None
    #: The operator disarms at this plan time (the host sends DISARM from then on).
    disarm_at_s: float | None = None

    @property
    def stop_due(self) -> bool:
        if self.expect_stop is not None:
            return self.expect_stop
        return any(f.kind in STOPPING_KINDS for f in self.faults)

    @property
    def start_s(self) -> float:
        """When the first fault of the plan begins (0 for an empty plan)."""
        return min((f.start_s for f in self.faults), default=0.0)


# -- plans from TOML ---------------------------------------------------------------------
_SPEC_FIELDS = {"kind": str, "probability": float, "start_s": float, "end_s": float,
                "delay_s": float, "replay_age": int, "rate_hz": float, "babble_id": int,
                "sim_only": bool, "on_s": float, "off_s": float, "store_match": str}


def _resolve_ids(raw: Any, codec: Codec, where: str) -> tuple[int, ...]:
    if not isinstance(raw, list):
        raise ConfigError(f"{where}: 'messages' must be a list of message names or IDs")
    ids = []
    for item in raw:
        if isinstance(item, bool) or not isinstance(item, int | str):
            raise ConfigError(f"{where}: message {item!r} is neither a name nor an ID")
        if isinstance(item, str):
            try:
                ids.append(codec.info(item).frame_id)
            except ValueError:
                raise ConfigError(f"{where}: unknown message {item!r}") from None
        else:
            ids.append(item)
    return tuple(ids)


def plan_from_mapping(data: Mapping[str, Any], codec: Codec, source: str) -> FaultPlan:
    """A plan from parsed TOML; every problem is a one-line :class:`ConfigError`."""
    known = {"name", "expect_stop", "disarm_at_s", "fault"}
    extra = sorted(set(data) - known)
    if extra:
        raise ConfigError(f"{source}: unknown key {extra[0]!r} (expected {sorted(known)})")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise ConfigError(f"{source}: 'name' must be a non-empty string")
    expect = data.get("expect_stop")
    if expect is not None and not isinstance(expect, bool):
        raise ConfigError(f"{source}: 'expect_stop' must be true or false")
    disarm = data.get("disarm_at_s")
    if disarm is not None and (isinstance(disarm, bool) or not isinstance(disarm, int | float)
                               or not math.isfinite(disarm) or disarm < 0):
        raise ConfigError(f"{source}: 'disarm_at_s' must be a time >= 0 in seconds")
    raw_faults = data.get("fault", [])
    if not isinstance(raw_faults, list) or not all(isinstance(f, dict) for f in raw_faults):
        raise ConfigError(f"{source}: faults go in [[fault]] tables")
    specs = tuple(_spec_from_table(raw, codec, f"{source}: fault {k}")
                  for k, raw in enumerate(raw_faults, 1))
    return FaultPlan(name, specs, expect, None if disarm is None else float(disarm))


def _spec_from_table(raw: Mapping[str, Any], codec: Codec, where: str) -> FaultSpec:
    """One ``[[fault]]`` table of a plan file."""
    kwargs: dict[str, Any] = {}
    for key, value in raw.items():
        if key == "messages":
            kwargs["ids"] = _resolve_ids(value, codec, where)
        elif key == "signals":
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"{where}: 'signals' must be a list of signal names")
            kwargs["signals"] = tuple(value)
        elif key == "values":
            if not isinstance(value, dict) or not all(
                    isinstance(v, int | float) and not isinstance(v, bool)
                    for v in value.values()):
                raise ConfigError(f"{where}: 'values' must be a table of signal = number")
            kwargs["values"] = tuple((str(n), float(v)) for n, v in value.items())
        else:
            kwargs[key] = _field_value(key, value, where)
    if "kind" not in kwargs:
        raise ConfigError(f"{where}: field 'kind' missing")
    try:
        return FaultSpec(**kwargs)
    except ValueError as err:
        raise ConfigError(f"{where}: {err}") from None


def _field_value(key: str, value: Any, where: str) -> Any:
    kind = _SPEC_FIELDS.get(key)
    if kind is None:
        raise ConfigError(f"{where}: unknown field {key!r}")
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (isinstance(value, bool) and kind is not bool):
        raise ConfigError(f"{where}: field {key!r} must be a {kind.__name__}")
    return value


def load_plan(name_or_path: str | Path, codec: Codec) -> FaultPlan:
    """A built-in plan by name, or a plan TOML file."""
    text = str(name_or_path)
    if text in BUILTIN_PLANS:
        return builtin_plan(text, codec)
    path = Path(text)
    if not path.is_file():
        raise ConfigError(f"{text}: no such fault plan file or built-in plan "
                          f"(built-in: {', '.join(BUILTIN_PLANS)})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"{path}: cannot read fault plan: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML: {err}") from None
    return plan_from_mapping(data, codec, str(path))


# -- built-in plans ----------------------------------------------------------------------
#: When the single-event plans begin, in simulated seconds: 4 s after the firmware
#: starts driving (after its standstill calibration hold), well into steady running.
FAULT_START_S = FirmwareConfig.calibration_hold_s + 4.0
SENSOR_MESSAGES = ("PLANT_MotorEncoder", "PLANT_TrackEncoders", "PLANT_ImuGyro",
                   "PLANT_ImuAccel", "PLANT_Springs")


def builtin_plan(name: str, codec: Codec, start_s: float = FAULT_START_S) -> FaultPlan:
    def ids(*names: str) -> tuple[int, ...]:
        return tuple(codec.info(n).frame_id for n in names)

    t = start_s
    period = codec.info("FW_MotorCommand").cycle_time_s or 0.02
    plans = {
        "none": FaultPlan("none", ()),
        "drop5-flip1": FaultPlan("drop5-flip1", (
            FaultSpec("drop", probability=0.05),
            FaultSpec("bitflip", probability=0.01),
        ), expect_stop=False),
        "host-silence": FaultPlan("host-silence", (
            FaultSpec("silence", start_s=t, ids=ids("HOST_Command")),)),
        "sensor-silence": FaultPlan("sensor-silence", (
            FaultSpec("silence", start_s=t, ids=ids(*SENSOR_MESSAGES)),)),
        "babbling": FaultPlan("babbling", (
            FaultSpec("babble", start_s=t, end_s=t + 1.0, rate_hz=3000.0, babble_id=0),)),
        "jitter": FaultPlan("jitter", (
            FaultSpec("duplicate", probability=0.02),
            FaultSpec("reorder", probability=0.02),
            FaultSpec("delay", probability=0.02, delay_s=0.004),
        ), expect_stop=False),
        "replay-host": FaultPlan("replay-host", (
            FaultSpec("replay", probability=0.2, start_s=t, replay_age=4,
                      ids=ids("HOST_Command")),), expect_stop=True),
        "frozen-encoder": FaultPlan("frozen-encoder", (
            FaultSpec("freeze_counter", start_s=t, ids=ids("PLANT_MotorEncoder")),
        ), expect_stop=True),
        "frozen-shaft-value": FaultPlan("frozen-shaft-value", (
            FaultSpec("freeze_value", start_s=t, ids=ids("PLANT_MotorEncoder"),
                      signals=("ShaftCount",)),), expect_stop=True),
        "frozen-track-value": FaultPlan("frozen-track-value", (
            FaultSpec("freeze_value", start_s=t, ids=ids("PLANT_TrackEncoders"),
                      signals=("CountA",)),), expect_stop=True),
        "replay-encoder-old": FaultPlan("replay-encoder-old", tuple(
            FaultSpec("replay", probability=0.01, start_s=t, replay_age=age,
                      ids=ids("PLANT_MotorEncoder", "PLANT_TrackEncoders"))
            for age in (13, 14, 15)), expect_stop=True),
        "replay-host-arm": FaultPlan("replay-host-arm", (
            FaultSpec("replay", start_s=t, ids=ids("HOST_Command"), store_match="Request=ARM"),
        ), expect_stop=True, disarm_at_s=t),
        "lost-disarm": FaultPlan("lost-disarm", (
            FaultSpec("replay", start_s=t - period, end_s=t, replay_age=14,
                      ids=ids("HOST_Command")),), expect_stop=True, disarm_at_s=t),
        "babbling-intermittent": FaultPlan("babbling-intermittent", (
            FaultSpec("babble", start_s=t, end_s=t + 2.0, rate_hz=3000.0, on_s=period,
                      off_s=period),), expect_stop=True),
        "babbling-40": FaultPlan("babbling-40", (
            FaultSpec("babble", start_s=t, end_s=t + 4.0, rate_hz=40 / period),),
            expect_stop=True),
        "can-fd": FaultPlan("can-fd", (
            FaultSpec("fd", start_s=t, ids=ids("HOST_Command")),), expect_stop=True),
        "stall-firmware": FaultPlan("stall-firmware", (
            FaultSpec("stall", start_s=t, end_s=t + 0.3),), expect_stop=True),
        "stall-firmware-2s": FaultPlan("stall-firmware-2s", (
            FaultSpec("stall", start_s=t, end_s=t + 2.0),), expect_stop=True),
        # a second host's frames: each host command again, 2 ms later, one counter behind
        "second-host": FaultPlan("second-host", (
            FaultSpec("replay", start_s=t, replay_age=1, ids=ids("HOST_Command")),),
            expect_stop=True),
        **_value_plans(t, ids),
    }
    try:
        return plans[name]
    except KeyError:
        raise ConfigError(f"unknown fault plan {name!r} "
                          f"(built-in: {', '.join(BUILTIN_PLANS)})") from None


#: Valid frames with values no true sensor gives (docs/value-plausibility.md): message,
#: fault kind and the signals' values (set_value) or offsets (offset_value).
VALUE_PLANS: dict[str, tuple[str, str, tuple[tuple[str, float], ...]]] = {
    "supply-0v": ("PLANT_MotorEncoder", "set_value", (("SupplyVoltage", 0.0),)),
    "supply-51v": ("PLANT_MotorEncoder", "set_value", (("SupplyVoltage", 51.0),)),
    "accel-32": ("PLANT_ImuAccel", "set_value", (("AccelX", 32.0),)),
    "gyro-3.2": ("PLANT_ImuGyro", "set_value", (("GyroZ", 3.2),)),
    "spring-20mm": ("PLANT_Springs", "set_value", (("CompressionA", 20.0),)),
    "spring-0mm": ("PLANT_Springs", "set_value", (("CompressionA", 0.0),)),
    #: 300 counts = 4.6 mm: a jump of 230 mm/s in one sample, inside the odometer's jump
    #: limit (300 mm/s), so only the comparison with the tracks sees it
    "odometer-offset": ("PLANT_Odometer", "offset_value", (("OdometerCount", 300.0),)),
}


def _value_plans(t: float, ids: Callable[..., tuple[int, ...]]) -> dict[str, FaultPlan]:
    return {name: FaultPlan(name, (FaultSpec(kind, start_s=t, ids=ids(message),
                                             values=values),), expect_stop=True)
            for name, (message, kind, values) in VALUE_PLANS.items()}


#: Every built-in plan, in the order the campaign (``inpipe faults``) runs them.
BUILTIN_PLANS = ("none", "drop5-flip1", "host-silence", "sensor-silence", "babbling",
                 "jitter", "replay-host", "frozen-encoder", "frozen-shaft-value",
                 "frozen-track-value", "replay-encoder-old", "replay-host-arm", "lost-disarm",
                 "babbling-intermittent", "babbling-40", "can-fd", "stall-firmware",
                 "stall-firmware-2s", "second-host", *VALUE_PLANS)


def with_start(plan: FaultPlan, start_s: float) -> FaultPlan:
    """``plan`` with every timed fault shifted to begin at ``start_s``."""
    shift = start_s - plan.start_s
    return replace(plan, faults=tuple(
        replace(f, start_s=f.start_s + shift, end_s=f.end_s + shift) if f.start_s > 0.0
        else f for f in plan.faults))
