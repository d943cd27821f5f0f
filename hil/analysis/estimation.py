"""Estimation metrics and offline replay, both computed from frames only.

:class:`EstimationCollector` is a frame sink (like the report collector): it keeps, per
control cycle, the truth (SIM_TruthBody, SIM_TruthSlip), the sprocket encoder totals and
the firmware's estimate frames. :func:`estimation_metrics` turns that into the report's
``estimation`` section. :func:`replay_log` feeds a recorded log back through a fresh
firmware model (so through its estimator) and returns the estimate frames it sends, to be
compared with the ones in the log.

Metric definitions (README "Slip estimation"): slips are fractions; samples before the
end of start-up (the same rule as the report's section means) are left out; RMSE and NEES
use the cycles where the firmware flagged the track's estimate valid; a crossing is
``|s|`` rising through 0.05 (re-armed below 0.04); an estimate crossing more than
``MATCH_WINDOW_S`` away from every true crossing of that track, made while that track's
true ``|s|`` is below 0.05, is a false alarm (one made while the track truly slips is a
late detection: the latency says how late).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, NamedTuple

import can
import numpy as np

from dbc import Codec, Decoded, Unwrap
from firmware_model.encoder import Encoder
from firmware_model.estimator import ESTIMATE_FRAMES, MAP_FRAMES
from hil.analysis.recorder import DecodingListener
from hil.analysis.reports import (
    BendExitError,
    EstimatesWithoutTruth,
    EstimationFigures,
    EstimationSection,
    EstimatorColumns,
    MapEvent,
    MapFigures,
    MapMatchFigures,
    NetworkMapFigures,
    NoEstimates,
)
from hil.analysis.series import SeriesSetup, track_totals
from hil.analysis.streaming import StartGate, Triple, nan_max
from sim_plant.network import Network
from sim_plant.params import TRACKS

SLIP_THRESHOLD = 0.05
REARM_THRESHOLD = 0.04
MATCH_WINDOW_S = 1.0


@dataclass
class EstimationSeries:
    """One row per firmware estimate (paired with that cycle's truth); kept only with
    ``keep_series`` (the plot, scripts that look at every cycle)."""

    time_s: list[float] = field(default_factory=list)
    true_position_mm: list[float] = field(default_factory=list)
    true_slip: list[tuple[float, float, float]] = field(default_factory=list)
    counts: list[tuple[int, int, int]] = field(default_factory=list)
    slip: list[tuple[float, float, float]] = field(default_factory=list)
    slip_std: list[tuple[float, float, float]] = field(default_factory=list)
    valid: list[tuple[bool, bool, bool]] = field(default_factory=list)
    distance_mm: list[float] = field(default_factory=list)
    distance_std_mm: list[float] = field(default_factory=list)

    def add(self, row: EstimateRow) -> None:
        self.time_s.append(row.time_s)
        self.true_position_mm.append(row.true_position_mm)
        self.true_slip.append(row.true_slip)
        self.counts.append(row.counts)
        self.slip.append(row.slip)
        self.slip_std.append(row.slip_std)
        self.valid.append(row.valid)
        self.distance_mm.append(row.distance_mm)
        self.distance_std_mm.append(row.distance_std_mm)


class EstimateRow(NamedTuple):
    """One firmware estimate with that cycle's truth and sprocket encoder totals; the
    FW_MapEstimate fields are NaN / -1 / False where that frame did not come."""

    time_s: float
    true_position_mm: float
    true_segment: int
    true_slip: Triple
    counts: tuple[int, int, int]
    slip: Triple
    slip_std: Triple
    valid: tuple[bool, bool, bool]
    common_mode: bool
    distance_mm: float
    distance_std_mm: float
    speed_mm_s: float
    segment: int
    map_matched: bool
    map_mismatch: bool


class _Crossings:
    """Times at which a magnitude rises through SLIP_THRESHOLD (where usable); the
    detector re-arms only once it has fallen below REARM_THRESHOLD (hysteresis)."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.armed = True

    def add(self, t: float, magnitude: float) -> bool:
        """Take one sample; True if it is a crossing."""
        if self.armed and magnitude >= SLIP_THRESHOLD:
            self.times.append(t)
            self.armed = False
            return True
        if not self.armed and magnitude < REARM_THRESHOLD:
            self.armed = True
        return False


class _SlipFigures:
    """Running slip figures over the estimates after start-up: per track the valid
    share, RMSE, largest error, the true and estimated crossings; over all tracks the
    NEES terms, the common mode's observable share, the largest true slips."""

    def __init__(self) -> None:
        self.rows = 0
        self.valid = [0, 0, 0]
        self.squared = [0.0, 0.0, 0.0]
        self.max_err = [-math.inf, -math.inf, -math.inf]
        self.max_true = [-math.inf, -math.inf, -math.inf]
        self.nees_sum = 0.0
        self.nees_terms = 0
        self.common = 0
        self.true_cross = [_Crossings() for _ in TRACKS]
        self.est_cross = [_Crossings() for _ in TRACKS]
        #: per track, the times of the estimate's crossings made while the true |s| was
        #: below the threshold (the only ones that can be false alarms)
        self.est_cross_true_low: list[list[float]] = [[] for _ in TRACKS]

    def add(self, row: EstimateRow) -> None:
        self.rows += 1
        self.common += row.common_mode
        t = row.time_s
        for j in range(3):
            true, est = row.true_slip[j], row.slip[j]
            self.max_true[j] = nan_max(self.max_true[j], abs(true))
            self.true_cross[j].add(t, abs(true))
            if not row.valid[j]:
                continue
            e = est - true
            self.valid[j] += 1
            self.squared[j] += e * e
            self.max_err[j] = nan_max(self.max_err[j], abs(e))
            self.nees_sum += (e / max(row.slip_std[j], 1e-5)) ** 2
            self.nees_terms += 1
            if self.est_cross[j].add(t, abs(est)) and abs(true) < SLIP_THRESHOLD:
                self.est_cross_true_low[j].append(t)

    def latency(self, j: int) -> float | None:
        true_cross, est_cross = self.true_cross[j].times, self.est_cross[j].times
        if not true_cross:
            return None
        after = [c for c in est_cross if c >= true_cross[0] - MATCH_WINDOW_S]
        return _round(after[0] - true_cross[0], 3) if after else None

    @property
    def false_alarms(self) -> int:
        return sum(1 for j in range(3) for c in self.est_cross_true_low[j]
                   if not any(abs(c - tc) <= MATCH_WINDOW_S
                              for tc in self.true_cross[j].times))

    def section(self) -> dict[str, Any]:
        per = list(enumerate(TRACKS))
        return {
            "slip_rmse": {name: _round(math.sqrt(self.squared[j] / self.valid[j]))
                          if self.valid[j] else None for j, name in per},
            "slip_max_abs_error": {name: _round(self.max_err[j]) if self.valid[j] else None
                                   for j, name in per},
            "slip_valid_fraction": {name: round(self.valid[j] / self.rows, 4)
                                    if self.rows else 0.0 for j, name in per},
            "common_mode_observable_fraction": round(self.common / self.rows, 4)
            if self.rows else 0.0,
            "detection_latency_s": {name: self.latency(j) for j, name in per},
            "false_alarms": self.false_alarms,
            "max_true_abs_slip": {name: _round(self.max_true[j]) for j, name in per}
            if self.rows else {},
        }


class _MapFigures:
    """Running map-matching figures over every estimate: the distance error at each
    bend's exit, the segment's correct share from the first bend's end on, the matched
    and mismatched shares (see :func:`estimation_metrics`)."""

    def __init__(self, network: Network, contact_length_mm: float) -> None:
        bends = [seg for seg in network.segments if seg.radius_mm is not None]
        self.bends = bends
        self.exit_error: list[float | None] = [None] * len(bends)
        # bend indices by the true position at which their exit error is taken
        self._order = sorted(range(len(bends)), key=lambda k: bends[k].s_end_mm)
        self._thresholds = [bends[k].s_end_mm + contact_length_mm / 2.0 for k in self._order]
        self._next = 0
        self.first: EstimateRow | None = None
        self.last_error = math.nan
        self.rows = 0
        self.have_segment = False
        self.from_first = 0
        self.hits = 0
        self.matched = 0
        self.mismatch = 0

    def add(self, row: EstimateRow) -> None:
        if self.first is None:
            self.first = row
        first = self.first
        pos = row.true_position_mm
        err = (row.distance_mm - first.distance_mm) - (pos - first.true_position_mm)
        self.last_error = err
        self.rows += 1
        while self._next < len(self._thresholds) and pos >= self._thresholds[self._next]:
            self.exit_error[self._order[self._next]] = err
            self._next += 1
        have = row.segment >= 0
        self.have_segment |= have
        if have and self.bends and pos >= self.bends[0].s_end_mm:
            self.from_first += 1
            self.hits += row.segment == row.true_segment
        self.matched += row.map_matched
        self.mismatch += row.map_mismatch

    def section(self, last_position_mm: float, events: list[dict[str, Any]]) -> MapFigures:
        exits = []
        for k, seg in enumerate(self.bends):
            err = self.exit_error[k]
            if err is None and self.rows and last_position_mm > seg.s_end_mm:
                err = self.last_error  # the run ended before: its last cycle
            exits.append(BendExitError(seg.name, None if err is None else round(float(err), 3)))
        correct = None
        if self.bends and self.have_segment and self.from_first:
            correct = round(self.hits / self.from_first * 100.0, 3)
        matching = MapMatchFigures(
            map_matched_fraction=round(self.matched / self.rows, 4),
            map_mismatch_fraction=round(self.mismatch / self.rows, 4),
            map_events=tuple(MapEvent(**event) for event in events),
        ) if self.have_segment else None
        return MapFigures(NetworkMapFigures(tuple(exits), correct), matching)


class EstimationCollector(DecodingListener):
    """Frame sink: truth, encoder totals and the firmware's estimates per cycle, kept as
    running figures (:func:`estimation_metrics`), and as a series with ``keep_series``."""

    def __init__(self, codec: Codec, setup: SeriesSetup, cycle_frame: str = "SIM_Sync", *,
                 keep_series: bool = False) -> None:
        self.codec = codec
        self.setup = setup
        #: The frame that starts a cycle: SIM_Sync (its SimTime) in lockstep, on the wall
        #: clock the period's first sensor frame (its stamp).
        self.cycle_frame = cycle_frame
        self.series = EstimationSeries() if keep_series else None
        self.samples = 0
        self.first: EstimateRow | None = None
        self.last: EstimateRow | None = None
        #: The first estimate with the truth beside it (on the wall clock the first
        #: estimates may come before the first truth frame): the distances' reference.
        self.first_truth: EstimateRow | None = None
        self.valid_all = [0, 0, 0]
        self.map_events: list[dict[str, Any]] = []
        self.slips = _SlipFigures()
        self._after_startup = StartGate[EstimateRow](setup.startup())
        self.map = _MapFigures(setup.network, setup.contact_length_mm)
        self.odometer_frames = 0
        modulus = codec.wrap_modulus("PLANT_TrackEncoders", "CountA")
        self._encoders = tuple(Encoder(modulus) for _ in range(3))
        self._totals = (0, 0, 0)
        self._position = math.nan
        self._unwrap_position = Unwrap(codec.wrap_span("SIM_TruthBody", "Position"))
        self._unwrap_distance = Unwrap(codec.wrap_span("FW_OdometryEstimate", "Distance"))
        self._slip = (math.nan, math.nan, math.nan)
        self._time = math.nan
        self._segment = -1
        self._est: dict[str, dict[str, float]] = {}
        self._event_seq = 0
        self._event_names = codec.choices("FW_MapEvent", "Event")
        self.map_frames = 0
        self._finished = False

    def on_frame(self, msg: can.Message, d: Decoded | None) -> None:
        if d is None:
            return
        s = d.signals
        if d.name == self.cycle_frame:
            self._time = float(s["SimTime"]) if d.name == "SIM_Sync" else msg.timestamp
            self._est = {}
        take = self._take.get(d.name)
        if take is not None:
            take(self, d)
        elif d.name in MAP_FRAMES:
            self._map_frame(d)
        elif d.name in ESTIMATE_FRAMES:
            self._est[d.name] = {k: float(v) for k, v in s.items()}
            if all(name in self._est for name in ESTIMATE_FRAMES):
                self._push()
                self._est = {}

    def _track_encoders(self, d: Decoded) -> None:
        self._totals = track_totals(self._encoders, d.signals)

    def _odometer(self, d: Decoded) -> None:
        self.odometer_frames += 1

    def _truth_body(self, d: Decoded) -> None:
        self._position = self._unwrap_position(float(d.signals["Position"]))
        self._segment = int(d.signals["Segment"])

    def _truth_slip(self, d: Decoded) -> None:
        s = d.signals
        self._slip = (float(s["SlipA"]), float(s["SlipB"]), float(s["SlipC"]))

    def _sync(self, d: Decoded) -> None:
        self._time = float(d.signals["SimTime"])
        self._est = {}

    _take: ClassVar[dict[str, Callable[[EstimationCollector, Decoded], None]]] = {
        "PLANT_TrackEncoders": _track_encoders, "PLANT_Odometer": _odometer,
        "SIM_TruthBody": _truth_body, "SIM_TruthSlip": _truth_slip, "SIM_Sync": _sync}

    def _map_frame(self, d: Decoded) -> None:
        self._est[d.name] = {k: float(v) for k, v in d.signals.items()}
        self.map_frames += 1
        if d.name == "FW_MapEvent":
            self._on_event(self._est[d.name])

    def _on_event(self, event: dict[str, float]) -> None:
        seq = int(event["EventSeq"])
        if seq == self._event_seq:
            return
        self._event_seq = seq
        self.map_events.append({
            "time_s": round(self._time, 3),
            "event": self._event_names.get(int(event["Event"]), str(int(event["Event"]))),
            "segment": int(event["Segment"]),
            "correction_mm": round(event["Correction"], 2),
            "fix_std_mm": round(event["FixStd"], 2),
            "true_position_mm": round(self._position, 2),
        })

    def _push(self) -> None:
        pos = self._est.get("FW_MapEstimate")
        slip = self._est["FW_SlipEstimate"]
        std = self._est["FW_SlipStd"]
        odo = self._est["FW_OdometryEstimate"]
        row = EstimateRow(
            time_s=self._time, true_position_mm=self._position, true_segment=self._segment,
            true_slip=self._slip, counts=self._totals,
            slip=(slip["SlipA"], slip["SlipB"], slip["SlipC"]),
            slip_std=(std["SlipStdA"], std["SlipStdB"], std["SlipStdC"]),
            valid=(slip["ValidA"] == 1, slip["ValidB"] == 1, slip["ValidC"] == 1),
            common_mode=slip["CommonModeObservable"] == 1,
            distance_mm=self._unwrap_distance(odo["Distance"]), speed_mm_s=odo["Speed"],
            distance_std_mm=self._est["FW_BendEstimate"]["DistanceStd"],
            segment=-1 if pos is None else int(pos["Segment"]),
            map_matched=pos is not None and pos["MapMatched"] == 1,
            map_mismatch=pos is not None and pos["MapMismatch"] == 1)
        self.samples += 1
        if self.first is None:
            self.first = row
        self.last = row
        if self.first_truth is None and row.true_position_mm == row.true_position_mm:
            self.first_truth = row
        for j in range(3):
            self.valid_all[j] += row.valid[j]
        if self.first_truth is not None:
            self.map.add(row)
        if self._after_startup.add(row.time_s, row.counts, row):
            self.slips.add(row)
        if self.series is not None:
            self.series.add(row)

    def finish(self) -> None:
        """At the end of the run (idempotent): start-up's held rows where it never
        ended."""
        if not self._finished:
            self._finished = True
            for row in self._after_startup.held:
                self.slips.add(row)


def _round(value: float | None, digits: int = 5) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(value, digits)


def _without_truth(c: EstimationCollector, first: EstimateRow, last: EstimateRow,
                   naive: float) -> EstimatesWithoutTruth:
    """What the estimation section gives from the robot's frames alone."""
    return EstimatesWithoutTruth(
        samples=c.samples,
        odometer_wheel=c.odometer_frames > 0,
        estimated_distance_mm=round(float(last.distance_mm - first.distance_mm), 2),
        final_distance_std_mm=round(float(last.distance_std_mm), 2),
        final_speed_mm_s=round(float(last.speed_mm_s), 3),
        naive_distance_mm=round(naive, 2),
        slip_valid_fraction={name: round(c.valid_all[j] / c.samples, 4)
                             for j, name in enumerate(TRACKS)},
        needs_truth=("slip_rmse", "slip_max_abs_error", "detection_latency_s",
                     "false_alarms", "distance_error_percent", "nees_mean"),
    )


def estimation_metrics(collector: EstimationCollector) -> EstimationSection:
    """The report's ``estimation`` section (definitions in the module docstring;
    ``distance_error_after_exit_mm``: estimated minus true distance travelled at the
    first cycle the true centre is half a contact length past each bend's end (the
    whole track contact out of the bend, the turn rate's exit ramp over), or at the
    last cycle when the run ends before that; ``segment_correct_percent``: share of
    the cycles from the first bend's end on whose FW_MapEstimate segment is the true
    one, null without the map)."""
    collector.finish()
    n, first, last = collector.samples, collector.first, collector.last
    odometer = collector.odometer_frames > 0
    if n < 2 or first is None or last is None:
        return NoEstimates(n, odometer)
    ref = collector.first_truth
    moved = np.asarray(last.counts, dtype=float) - \
        np.asarray((first if ref is None else ref).counts, dtype=float)
    naive = float(moved.mean() * collector.setup.mm_per_count)
    if ref is None:  # no truth frames on the bus
        return _without_truth(collector, first, last, naive)
    slips = collector.slips
    true_distance = float(last.true_position_mm - ref.true_position_mm)
    distance = float(last.distance_mm - ref.distance_mm)
    figures = slips.section()
    return EstimationFigures(
        samples=n,
        odometer_wheel=odometer,
        slip_rmse=figures["slip_rmse"],
        slip_max_abs_error=figures["slip_max_abs_error"],
        slip_valid_fraction=figures["slip_valid_fraction"],
        common_mode_observable_fraction=figures["common_mode_observable_fraction"],
        detection_latency_s=figures["detection_latency_s"],
        false_alarms=figures["false_alarms"],
        max_true_abs_slip=figures["max_true_abs_slip"],
        true_distance_mm=round(true_distance, 2),
        estimated_distance_mm=round(distance, 2),
        final_distance_std_mm=round(float(last.distance_std_mm), 2),
        distance_error_percent=_round((distance - true_distance) / true_distance * 100.0,
                                      4) if true_distance else None,
        distance_error_mm=round(distance - true_distance, 3),
        map=collector.map.section(last.true_position_mm, collector.map_events),
        naive_distance_mm=round(naive, 2),
        naive_distance_error_percent=_round((naive - true_distance) / true_distance
                                            * 100.0, 4) if true_distance else None,
        nees_mean=_round(slips.nees_sum / slips.nees_terms, 3)
        if slips.nees_terms else None,
    )


#: Estimator columns of a campaign row (``inpipe faults``), from the run report.
CAMPAIGN_COLUMNS = tuple(f.name for f in fields(EstimatorColumns))


def campaign_columns(est: EstimationSection) -> EstimatorColumns:
    """The estimator's figures for a campaign row, from a report's ``estimation``
    section (all None without the truth to compare with)."""
    if not isinstance(est, EstimationFigures):
        return EstimatorColumns(None, None, None, None)
    rmse = [v for v in est.slip_rmse.values() if v is not None]
    return EstimatorColumns(
        estimator_distance_error_percent=est.distance_error_percent,
        slip_rmse_max=max(rmse) if rmse else None,
        false_alarms=est.false_alarms,
        nees_mean=est.nees_mean,
    )


def _num(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def format_estimation(est: EstimationSection) -> str:
    """One block of text for a run's ``estimation`` section."""
    if isinstance(est, EstimatesWithoutTruth):
        return (f"estimation (no truth on the bus): estimated distance "
                f"{est.estimated_distance_mm:.1f} mm (naive odometry "
                f"{est.naive_distance_mm:.1f} mm), final one-sigma "
                f"{est.final_distance_std_mm:.1f} mm; errors need the truth frames")
    if isinstance(est, NoEstimates):
        return "estimation: no estimates"

    def tracks(values: Mapping[str, float | None], scale: float = 1.0,
               digits: int = 2) -> str:
        return " ".join(f"{k} {'-' if v is None else format(v * scale, f'.{digits}f')}"
                        for k, v in values.items())

    wheel = "with odometer wheel" if est.odometer_wheel else "WITHOUT odometer wheel"
    lines = [
        f"estimation ({wheel}): slip RMSE [points] {tracks(est.slip_rmse, 100.0)}; "
        f"valid {tracks(est.slip_valid_fraction, 100.0, 0)} %; common mode observable "
        f"{est.common_mode_observable_fraction * 100.0:.0f} %",
        f"  detection latency [s] {tracks(est.detection_latency_s, 1.0, 3)}; false alarms "
        f"{est.false_alarms}; mean NEES {est.nees_mean}",
        f"  distance error {_num(est.distance_error_percent, '+.3f')} % "
        f"({_num(est.distance_error_mm, '+.2f')} mm; naive odometry "
        f"{_num(est.naive_distance_error_percent, '+.3f')} %), final one-sigma "
        f"{_num(est.final_distance_std_mm, '.1f')} mm",
    ]
    matching = est.map.matching
    if matching is not None:
        on_network = est.map.network
        exits = ", ".join(f"{e.segment} {'-' if e.error_mm is None else e.error_mm}"
                          for e in (on_network.distance_error_after_exit_mm
                                    if on_network is not None else ()))
        kinds: dict[str, int] = {}
        for event in matching.map_events:
            kinds[event.event] = kinds.get(event.event, 0) + 1
        seg = None if on_network is None else on_network.segment_correct_percent
        lines.append(
            f"  map: error after bend exits [mm] {exits or '-'}; segment correct "
            f"{'-' if seg is None else f'{seg:.2f}'} %; map events "
            f"{', '.join(f'{n} {k}' for k, n in kinds.items()) or 'none'}")
    return "\n".join(lines)
