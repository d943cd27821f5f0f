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
``MATCH_WINDOW_S`` away from every true crossing of that track is a false alarm.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import can
import numpy as np

from dbc import Codec, Decoded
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
from hil.analysis.series import startup_end_index, track_totals
from sim_plant.network import Network
from sim_plant.params import TRACKS, RobotParams

SLIP_THRESHOLD = 0.05
REARM_THRESHOLD = 0.04
MATCH_WINDOW_S = 1.0


@dataclass
class EstimationSeries:
    """One row per firmware estimate (paired with that cycle's truth)."""

    time_s: list[float] = field(default_factory=list)
    true_position_mm: list[float] = field(default_factory=list)
    true_slip: list[tuple[float, float, float]] = field(default_factory=list)
    counts: list[tuple[int, int, int]] = field(default_factory=list)
    slip: list[tuple[float, float, float]] = field(default_factory=list)
    slip_std: list[tuple[float, float, float]] = field(default_factory=list)
    valid: list[tuple[bool, bool, bool]] = field(default_factory=list)
    common_mode: list[bool] = field(default_factory=list)
    distance_mm: list[float] = field(default_factory=list)
    distance_std_mm: list[float] = field(default_factory=list)
    speed_mm_s: list[float] = field(default_factory=list)
    curvature_per_m: list[float] = field(default_factory=list)
    orientation_deg: list[float] = field(default_factory=list)
    bend_valid: list[bool] = field(default_factory=list)
    true_segment: list[int] = field(default_factory=list)
    #: From FW_MapEstimate (NaN / -1 where that frame did not come this cycle).
    network_distance_mm: list[float] = field(default_factory=list)
    segment: list[int] = field(default_factory=list)
    map_matched: list[bool] = field(default_factory=list)
    map_mismatch: list[bool] = field(default_factory=list)
    #: Map-matching events as FW_MapEvent announced them (one per new EventSeq).
    map_events: list[dict[str, Any]] = field(default_factory=list)


class EstimationCollector(DecodingListener):
    """Frame sink: truth, encoder totals and the firmware's estimates per cycle."""

    def __init__(self, codec: Codec, cycle_frame: str = "SIM_Sync") -> None:
        self.codec = codec
        #: The frame that starts a cycle: SIM_Sync (its SimTime) in lockstep, on the wall
        #: clock the period's first sensor frame (its stamp).
        self.cycle_frame = cycle_frame
        self.series = EstimationSeries()
        self.odometer_frames = 0
        modulus = codec.wrap_modulus("PLANT_TrackEncoders", "CountA")
        self._encoders = tuple(Encoder(modulus) for _ in range(3))
        self._totals = (0, 0, 0)
        self._position = math.nan
        self._slip = (math.nan, math.nan, math.nan)
        self._time = math.nan
        self._segment = -1
        self._est: dict[str, dict[str, float]] = {}
        self._event_seq = 0
        self._event_names = codec.choices("FW_MapEvent", "Event")
        self.map_frames = 0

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
        self._position = float(d.signals["Position"])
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
        self.series.map_events.append({
            "time_s": round(self._time, 3),
            "event": self._event_names.get(int(event["Event"]), str(int(event["Event"]))),
            "segment": int(event["Segment"]),
            "correction_mm": round(event["Correction"], 2),
            "fix_std_mm": round(event["FixStd"], 2),
            "true_position_mm": round(self._position, 2),
        })

    def _push(self) -> None:
        ser = self.series
        pos = self._est.get("FW_MapEstimate")
        ser.true_segment.append(self._segment)
        ser.network_distance_mm.append(math.nan if pos is None else pos["NetworkDistance"])
        ser.segment.append(-1 if pos is None else int(pos["Segment"]))
        ser.map_matched.append(pos is not None and pos["MapMatched"] == 1)
        ser.map_mismatch.append(pos is not None and pos["MapMismatch"] == 1)
        slip = self._est["FW_SlipEstimate"]
        std = self._est["FW_SlipStd"]
        odo = self._est["FW_OdometryEstimate"]
        bend = self._est["FW_BendEstimate"]
        ser.time_s.append(self._time)
        ser.true_position_mm.append(self._position)
        ser.true_slip.append(self._slip)
        ser.counts.append(self._totals)
        ser.slip.append((slip["SlipA"], slip["SlipB"], slip["SlipC"]))
        ser.slip_std.append((std["SlipStdA"], std["SlipStdB"], std["SlipStdC"]))
        ser.valid.append((slip["ValidA"] == 1, slip["ValidB"] == 1, slip["ValidC"] == 1))
        ser.common_mode.append(slip["CommonModeObservable"] == 1)
        ser.distance_mm.append(odo["Distance"])
        ser.speed_mm_s.append(odo["Speed"])
        ser.distance_std_mm.append(bend["DistanceStd"])
        ser.curvature_per_m.append(bend["Curvature"])
        ser.orientation_deg.append(bend["BendOrientation"])
        ser.bend_valid.append(bend["BendValid"] == 1)


def _rising(times: np.ndarray, magnitude: np.ndarray, usable: np.ndarray) -> list[float]:
    """Times at which ``magnitude`` rises through SLIP_THRESHOLD (where ``usable``); the
    detector re-arms only once it has fallen below REARM_THRESHOLD (hysteresis)."""
    out: list[float] = []
    armed = True
    for t, m, ok in zip(times, magnitude, usable, strict=True):
        if not ok:
            continue
        if armed and m >= SLIP_THRESHOLD:
            out.append(float(t))
            armed = False
        elif not armed and m < REARM_THRESHOLD:
            armed = True
    return out


def _round(value: float | None, digits: int = 5) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(value, digits)


def map_metrics(ser: EstimationSeries, network: Network | None,
                params: RobotParams) -> MapFigures:
    """Distance errors after each bend exit, segment correctness and the map events.

    ``distance_error_after_exit_mm``: estimated minus true distance travelled at the
    first cycle the true centre is half a contact length past each bend's end (the
    whole track contact out of the bend, the turn rate's exit ramp over), or at the
    last cycle when the run ends before that. ``segment_correct_percent``: share of
    the cycles from the first bend's end on whose FW_MapEstimate segment is the true
    one (null without the map)."""
    pos = np.asarray(ser.true_position_mm)
    est = np.asarray(ser.distance_mm)
    err = (est - est[0]) - (pos - pos[0])
    on_network = matching = None
    if network is not None:
        exits = []
        for seg in network.segments:
            if seg.radius_mm is None:
                continue
            after = np.nonzero(pos >= seg.s_end_mm + params.contact_length_mm / 2.0)[0]
            if after.size == 0 and pos.size and pos[-1] > seg.s_end_mm:
                after = np.array([pos.size - 1])  # the run ended before: its last cycle
            exits.append(BendExitError(seg.name, None if after.size == 0
                                       else round(float(err[after[0]]), 3)))
        bends = [seg for seg in network.segments if seg.radius_mm is not None]
        seg_est = np.asarray(ser.segment)
        have = seg_est >= 0
        correct = None
        if bends and have.any():
            from_first = (pos >= bends[0].s_end_mm) & have
            hits = seg_est[from_first] == np.asarray(ser.true_segment)[from_first]
            correct = round(float(hits.mean()) * 100.0, 3) if hits.size else None
        on_network = NetworkMapFigures(tuple(exits), correct)
    if any(s >= 0 for s in ser.segment):
        matching = MapMatchFigures(
            map_matched_fraction=round(float(np.mean(ser.map_matched)), 4),
            map_mismatch_fraction=round(float(np.mean(ser.map_mismatch)), 4),
            map_events=tuple(MapEvent(**event) for event in ser.map_events))
    return MapFigures(on_network, matching)


@dataclass
class _SlipFigures:
    """Per track: RMSE, largest error, valid share, detection latency; and over all
    tracks the false alarms and the mean NEES."""

    rmse: dict[str, float | None] = field(default_factory=dict)
    max_err: dict[str, float | None] = field(default_factory=dict)
    latency: dict[str, float | None] = field(default_factory=dict)
    valid_fraction: dict[str, float] = field(default_factory=dict)
    false_alarms: int = 0
    nees: float = math.nan


def _slip_figures(tt: np.ndarray, true: np.ndarray, est: np.ndarray, std: np.ndarray,
                  valid: np.ndarray) -> _SlipFigures:
    out = _SlipFigures()
    err = est - true
    nees_terms: list[np.ndarray] = []
    for j, name in enumerate(TRACKS):
        ok = valid[:, j]
        out.valid_fraction[name] = round(float(ok.mean()), 4) if ok.size else 0.0
        e = err[ok, j]
        out.rmse[name] = _round(float(np.sqrt(np.mean(e * e)))) if e.size else None
        out.max_err[name] = _round(float(np.max(np.abs(e)))) if e.size else None
        if e.size:
            nees_terms.append((e / np.maximum(std[ok, j], 1e-5)) ** 2)
        true_cross = _rising(tt, np.abs(true[:, j]), np.ones_like(ok))
        est_cross = _rising(tt, np.abs(est[:, j]), ok)
        if true_cross:
            after = [c for c in est_cross if c >= true_cross[0] - MATCH_WINDOW_S]
            out.latency[name] = _round(after[0] - true_cross[0], 3) if after else None
        else:
            out.latency[name] = None
        out.false_alarms += sum(
            1 for c in est_cross
            if not any(abs(c - tc) <= MATCH_WINDOW_S for tc in true_cross))
    if nees_terms:
        out.nees = float(np.mean(np.concatenate(nees_terms)))
    return out


def _without_truth(ser: EstimationSeries, odometer: bool, counts: np.ndarray,
                   mm_per_count: float) -> EstimatesWithoutTruth:
    """What the estimation section gives from the robot's frames alone."""
    n = len(ser.time_s)
    return EstimatesWithoutTruth(
        samples=n,
        odometer_wheel=odometer,
        estimated_distance_mm=round(float(ser.distance_mm[-1] - ser.distance_mm[0]), 2),
        final_distance_std_mm=round(float(ser.distance_std_mm[-1]), 2),
        final_speed_mm_s=round(float(ser.speed_mm_s[-1]), 3),
        naive_distance_mm=round(float((counts[-1] - counts[0]).mean() * mm_per_count), 2),
        slip_valid_fraction={name: round(float(np.mean([v[j] for v in ser.valid])), 4)
                             for j, name in enumerate(TRACKS)},
        needs_truth=("slip_rmse", "slip_max_abs_error", "detection_latency_s",
                     "false_alarms", "distance_error_percent", "nees_mean"),
    )


def estimation_metrics(collector: EstimationCollector, params: RobotParams,
                       target_mm_s: float, network: Network | None = None
                       ) -> EstimationSection:
    """The report's ``estimation`` section (definitions in the module docstring)."""
    ser = collector.series
    n = len(ser.time_s)
    odometer = collector.odometer_frames > 0
    if n < 2:
        return NoEstimates(n, odometer)
    t = np.asarray(ser.time_s)
    counts = np.asarray(ser.counts, dtype=float)
    mm_per_count = params.sprocket_mm_per_count
    if np.isnan(np.asarray(ser.true_position_mm)).all():  # no truth frames on the bus
        return _without_truth(ser, odometer, counts, mm_per_count)
    start = startup_end_index(counts, t, mm_per_count, target_mm_s)
    true = np.asarray(ser.true_slip)[start:]
    est = np.asarray(ser.slip)[start:]
    std = np.asarray(ser.slip_std)[start:]
    valid = np.asarray(ser.valid, dtype=bool)[start:]
    tt = t[start:]
    slips = _slip_figures(tt, true, est, std, valid)
    pos = np.asarray(ser.true_position_mm)
    true_distance = float(pos[-1] - pos[0])
    naive = float((counts[-1] - counts[0]).mean() * mm_per_count)
    distance = float(ser.distance_mm[-1] - ser.distance_mm[0])
    common = np.asarray(ser.common_mode, dtype=bool)[start:]
    return EstimationFigures(
        samples=n,
        odometer_wheel=odometer,
        slip_rmse=slips.rmse,
        slip_max_abs_error=slips.max_err,
        slip_valid_fraction=slips.valid_fraction,
        common_mode_observable_fraction=round(float(common.mean()), 4)
        if common.size else 0.0,
        detection_latency_s=slips.latency,
        false_alarms=slips.false_alarms,
        max_true_abs_slip={name: _round(float(np.max(np.abs(true[:, j]))))
                           for j, name in enumerate(TRACKS)} if true.size else {},
        true_distance_mm=round(true_distance, 2),
        estimated_distance_mm=round(distance, 2),
        final_distance_std_mm=round(float(ser.distance_std_mm[-1]), 2),
        distance_error_percent=_round((distance - true_distance) / true_distance * 100.0,
                                      4) if true_distance else None,
        distance_error_mm=round(distance - true_distance, 3),
        map=map_metrics(ser, network, params),
        naive_distance_mm=round(naive, 2),
        naive_distance_error_percent=_round((naive - true_distance) / true_distance
                                            * 100.0, 4) if true_distance else None,
        nees_mean=_round(slips.nees, 3),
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
