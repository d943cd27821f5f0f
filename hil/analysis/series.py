"""The per-cycle series a run's report is computed from: a frame sink that keeps, at each
cycle's closing frame, the truth, the sprocket encoder totals, spring compressions and
motor current; and the start-up rule (when the robot first runs at its commanded speed).

The collector keeps running figures (:mod:`hil.analysis.streaming`), not the series:
memory stays flat in the network's length. ``keep_series=True`` keeps the series too
(the plot, the scripts that look at every cycle).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import can

from dbc import Codec, Decoded, Unwrap, frame_bits_worst_case
from dbc.codec import Value
from firmware_model.encoder import Encoder
from hil.analysis.recorder import DecodingListener
from hil.analysis.streaming import (
    CycleSample,
    SectionWatch,
    Span,
    StartGate,
    Startup,
    WindowFigures,
)
from sim_plant.network import Network
from sim_plant.params import RobotParams

Signals = Mapping[str, Value]


def track_totals(encoders: tuple[Encoder, ...], signals: Mapping[str, Value]
                 ) -> tuple[int, int, int]:
    """The sprocket encoders' running totals [counts] after a PLANT_TrackEncoders frame."""
    a, b, c = (enc.update(int(signals[name])) for enc, name in
               zip(encoders, ("CountA", "CountB", "CountC"), strict=True))
    return a, b, c


@dataclass
class Series:
    """Per-cycle samples, pushed at each SIM_Sync."""

    time_s: list[float] = field(default_factory=list)
    position_mm: list[float] = field(default_factory=list)
    speed_mm_s: list[float] = field(default_factory=list)
    counts: list[tuple[int, int, int]] = field(default_factory=list)
    slip: list[tuple[float, float, float]] = field(default_factory=list)
    compression_mm: list[tuple[float, float, float]] = field(default_factory=list)
    current_a: list[float] = field(default_factory=list)  # motor current, PLANT_MotorEncoder


#: The frame that closes a cycle's sample: SIM_Sync in lockstep (time: its SimTime); on
#: the wall clock the last truth frame, or without truth the sprocket encoders (time:
#: the frame's stamp).
SAMPLE_FRAMES = ("SIM_Sync", "SIM_TruthSlip", "PLANT_TrackEncoders")


@dataclass(frozen=True)
class SectionSamples:
    """One pipe section's samples: inside it, in its steady part after start-up, and
    the figures between the first and last of each."""

    index: int
    inside: Span
    inside_figures: WindowFigures
    steady: Span
    steady_figures: WindowFigures | None


@dataclass(frozen=True)
class SeriesSetup:
    """What the running figures need: the network, the sprocket encoders' calibration,
    the robot's half length and the commanded speed (the start-up rule)."""

    network: Network
    mm_per_count: float
    half_length_mm: float
    contact_length_mm: float
    target_mm_s: float

    @classmethod
    def for_run(cls, network: Network, params: RobotParams, target_mm_s: float
                ) -> SeriesSetup:
        return cls(network, params.sprocket_mm_per_count, params.robot_length_mm / 2.0,
                   params.contact_length_mm, target_mm_s)

    def startup(self) -> Startup:
        return Startup(self.mm_per_count, self.target_mm_s, STARTUP_WINDOW_CYCLES,
                       STARTUP_FRACTION)


class ReportCollector(DecodingListener):
    """A frame sink: decodes what it is given and keeps the running figures of the
    per-cycle samples (with ``setup``), and the series itself with ``keep_series``."""

    def __init__(self, codec: Codec, sample_on: str = "SIM_Sync", *,
                 setup: SeriesSetup | None = None, keep_series: bool = False) -> None:
        if sample_on not in SAMPLE_FRAMES:
            raise ValueError(f"sample_on must be one of {SAMPLE_FRAMES}")
        self.codec = codec
        self.sample_on = sample_on
        self.series = Series() if keep_series else None
        self.setup = setup
        self.samples = 0
        #: The first and last samples, and the one at which start-up ended.
        self.first: CycleSample | None = None
        self.last: CycleSample | None = None
        self.start: CycleSample | None = None
        self._gate = StartGate[CycleSample](setup.startup()) if setup is not None else None
        self._watch = SectionWatch(setup.network, setup.half_length_mm) \
            if setup is not None else None
        self.frames = 0
        self.bits = 0
        self.undecodable = 0
        self.by_name: dict[str, int] = {}
        modulus = codec.wrap_modulus("PLANT_TrackEncoders", "CountA")
        self._encoders = tuple(Encoder(modulus) for _ in range(3))
        self._totals = (0, 0, 0)
        self._unwrap_position = Unwrap(codec.wrap_span("SIM_TruthBody", "Position"))
        self._truth: tuple[float, float] | None = None
        self._slip = (0.0, 0.0, 0.0)
        self._springs = (math.nan, math.nan, math.nan)
        self._current_a = math.nan
        self._sync_time_s: float | None = None
        #: SimTime of the first cycle the firmware drove the motor (FW_MotorCommand
        #: Mode = 1): the cycle it entered RUNNING. None: it never drove.
        self.drive_start_s: float | None = None

    def on_frame(self, msg: can.Message, d: Decoded | None) -> None:
        self.frames += 1
        self.bits += frame_bits_worst_case(len(msg.data))
        if d is None:
            self.undecodable += 1
            return
        self.by_name[d.name] = self.by_name.get(d.name, 0) + 1
        take = self._take.get(d.name)
        if take is not None:
            take(self, msg, d.signals)
        if d.name == self.sample_on:
            self._sample(msg, d)

    def _track_encoders(self, msg: can.Message, s: Signals) -> None:
        self._totals = track_totals(self._encoders, s)

    def _truth_body(self, msg: can.Message, s: Signals) -> None:
        self._truth = (self._unwrap_position(float(s["Position"])), float(s["Speed"]))

    def _truth_slip(self, msg: can.Message, s: Signals) -> None:
        self._slip = (float(s["SlipA"]), float(s["SlipB"]), float(s["SlipC"]))

    def _springs_frame(self, msg: can.Message, s: Signals) -> None:
        self._springs = (float(s["CompressionA"]), float(s["CompressionB"]),
                         float(s["CompressionC"]))

    def _motor_encoder(self, msg: can.Message, s: Signals) -> None:
        self._current_a = float(s["MotorCurrent"])

    def _motor_command(self, msg: can.Message, s: Signals) -> None:
        if self.drive_start_s is None and int(s["Mode"]) == 1:
            self.drive_start_s = self._sync_time_s if self.sample_on == "SIM_Sync" \
                else msg.timestamp

    def _sync(self, msg: can.Message, s: Signals) -> None:
        self._sync_time_s = float(s["SimTime"])

    _take: ClassVar[dict[str, Callable[[ReportCollector, can.Message, Signals], None]]] = {
        "PLANT_TrackEncoders": _track_encoders, "SIM_TruthBody": _truth_body,
        "SIM_TruthSlip": _truth_slip, "PLANT_Springs": _springs_frame,
        "PLANT_MotorEncoder": _motor_encoder, "FW_MotorCommand": _motor_command,
        "SIM_Sync": _sync}

    def _sample(self, msg: can.Message, d: Decoded) -> None:
        """The cycle's closing frame: one row of the series."""
        truth = self._truth
        if truth is None:
            if self.sample_on != "PLANT_TrackEncoders":
                return
            # the robot's frames only: no position, speed or slip
            truth, self._slip = (math.nan, math.nan), (math.nan, math.nan, math.nan)
        t = float(d.signals["SimTime"]) if d.name == "SIM_Sync" else msg.timestamp
        sample = CycleSample(t, truth[0], self._totals, self._slip, self._springs,
                             self._current_a)
        self.samples += 1
        if self.first is None:
            self.first = sample
        self.last = sample
        if self._gate is not None and self._watch is not None:
            started = self._gate.add(t, self._totals, sample)
            if started and self.start is None:
                self.start = sample
            self._watch.add(sample, started)
        ser = self.series
        if ser is not None:
            ser.time_s.append(t)
            ser.position_mm.append(truth[0])
            ser.speed_mm_s.append(truth[1])
            ser.counts.append(self._totals)
            ser.slip.append(self._slip)
            ser.compression_mm.append(self._springs)
            ser.current_a.append(self._current_a)

    @property
    def startup_sample(self) -> CycleSample | None:
        """The sample at which start-up ended; the first when it never did."""
        return self.start if self.start is not None else self.first

    def sections(self) -> list[SectionSamples]:
        """Per section the robot reached, its samples (the steady ones from the end of
        start-up on, or from the first sample when start-up never ended)."""
        live, gate = self._watch, self._gate
        if live is None or gate is None or self.setup is None:
            return []
        steady_watch = live
        if self.start is None:  # every sample counts: the steady spans from the start
            steady_watch = SectionWatch(self.setup.network, self.setup.half_length_mm)
            for sample in gate.held:
                steady_watch.add(sample, True)
        out = []
        for k, inside, _ in live.sections():
            steady = steady_watch.steady[k]
            out.append(SectionSamples(
                k, inside, live.window(inside), steady,
                steady_watch.window(steady) if steady.first is not None else None))
        return out


#: Start-up ends once the mean track speed over this many cycles reaches
#: STARTUP_FRACTION of the target (the firmware's ramp and the speed loop settling).
STARTUP_WINDOW_CYCLES = 10
STARTUP_FRACTION = 0.995
