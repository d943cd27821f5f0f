"""The run report, computed from the frames on the bus (truth frames included).

Per pipe section: mean track speeds from the sprocket encoder counts, Kim's theoretical
speeds, APE, largest true slip, mean spring compressions, largest motor current. Means
are taken over the part of the section where the whole robot length is inside it
("steady"); a section too short for that gets its means over the time the robot's centre
is in it and ``steady: false``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

from dbc import Codec, frame_bits_worst_case
from inpipe.errors import FrameError
from sim_plant.geometry import kim_track_speeds
from sim_plant.network import Network
from sim_plant.params import TRACKS, RobotParams

#: The network of the paper's scenario (the traverse time above is for it alone).
PAPER_NETWORK = "paper"
PAPER_TRAVERSE_TIME_S = 60.04  # the paper's own figure (3016.49 mm / 50.24 mm/s)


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


class ReportCollector:
    """A frame sink: decodes what it is given and keeps the per-cycle series."""

    def __init__(self, codec: Codec, bitrate: int = 500_000,
                 sample_on: str = "SIM_Sync") -> None:
        if sample_on not in SAMPLE_FRAMES:
            raise ValueError(f"sample_on must be one of {SAMPLE_FRAMES}")
        self.codec = codec
        self.bitrate = bitrate
        self.sample_on = sample_on
        self.series = Series()
        self.frames = 0
        self.bits = 0
        self.undecodable = 0
        self.by_name: dict[str, int] = {}
        self._modulus = codec.wrap_modulus("PLANT_TrackEncoders", "CountA")
        self._raw: tuple[int, int, int] | None = None
        self._totals = (0, 0, 0)
        self._truth: tuple[float, float] | None = None
        self._slip = (0.0, 0.0, 0.0)
        self._springs = (math.nan, math.nan, math.nan)
        self._current_a = math.nan
        self._sync_time_s: float | None = None
        #: SimTime of the first cycle the firmware drove the motor (FW_MotorCommand
        #: Mode = 1): the cycle it entered RUNNING. None: it never drove.
        self.drive_start_s: float | None = None

    def on_message_received(self, msg: can.Message) -> None:
        self.frames += 1
        self.bits += frame_bits_worst_case(len(msg.data))
        try:
            d = self.codec.decode(msg)
        except FrameError:
            self.undecodable += 1
            return
        self.by_name[d.name] = self.by_name.get(d.name, 0) + 1
        s = d.signals
        if d.name == "PLANT_TrackEncoders":
            raw = (int(s["CountA"]), int(s["CountB"]), int(s["CountC"]))
            if self._raw is not None:
                half = self._modulus // 2
                self._totals = tuple(  # type: ignore[assignment]
                    t + ((r - p + half) % self._modulus - half)
                    for t, r, p in zip(self._totals, raw, self._raw, strict=True))
            else:
                self._totals = raw
            self._raw = raw
        elif d.name == "SIM_TruthBody":
            self._truth = (float(s["Position"]), float(s["Speed"]))
        elif d.name == "SIM_TruthSlip":
            self._slip = (float(s["SlipA"]), float(s["SlipB"]), float(s["SlipC"]))
        elif d.name == "PLANT_Springs":
            self._springs = (float(s["CompressionA"]), float(s["CompressionB"]),
                             float(s["CompressionC"]))
        elif d.name == "PLANT_MotorEncoder":
            self._current_a = float(s["MotorCurrent"])
        elif d.name == "FW_MotorCommand":
            if self.drive_start_s is None and int(s["Mode"]) == 1:
                self.drive_start_s = self._sync_time_s if self.sample_on == "SIM_Sync" \
                    else msg.timestamp
        elif d.name == "SIM_Sync":
            self._sync_time_s = float(s["SimTime"])
        if d.name != self.sample_on:
            return
        truth = self._truth
        if truth is None:
            if self.sample_on != "PLANT_TrackEncoders":
                return
            # the robot's frames only: no position, speed or slip
            truth, self._slip = (math.nan, math.nan), (math.nan, math.nan, math.nan)
        ser = self.series
        ser.time_s.append(float(s["SimTime"]) if d.name == "SIM_Sync" else msg.timestamp)
        ser.position_mm.append(truth[0])
        ser.speed_mm_s.append(truth[1])
        ser.counts.append(self._totals)
        ser.slip.append(self._slip)
        ser.compression_mm.append(self._springs)
        ser.current_a.append(self._current_a)


def _per_track(values: Any) -> dict[str, float]:
    return {name: round(float(v), 4) for name, v in zip(TRACKS, values, strict=True)}


#: Start-up ends once the mean track speed over this many cycles reaches
#: STARTUP_FRACTION of the target (the firmware's ramp and the speed loop settling).
STARTUP_WINDOW_CYCLES = 10
STARTUP_FRACTION = 0.995


def startup_end_index(counts: np.ndarray, t: np.ndarray, mm_per_count: float,
                      target_mm_s: float) -> int:
    """First cycle at which the robot runs at its commanded speed (see README)."""
    n = STARTUP_WINDOW_CYCLES
    if len(t) <= n:
        return 0
    mean_counts = counts.mean(axis=1)
    speed = (mean_counts[n:] - mean_counts[:-n]) * mm_per_count / (t[n:] - t[:-n])
    reached = np.nonzero(np.abs(speed) >= STARTUP_FRACTION * abs(target_mm_s))[0]
    return int(reached[0]) + n if reached.size else 0


def section_rows(collector: ReportCollector, network: Network, params: RobotParams,
                 orientation_deg: float, target_mm_s: float) -> list[dict[str, Any]]:
    ser = collector.series
    t = np.asarray(ser.time_s)
    pos = np.asarray(ser.position_mm)
    counts = np.asarray(ser.counts, dtype=float)
    slip = np.asarray(ser.slip)
    comp = np.asarray(ser.compression_mm)
    current = np.asarray(ser.current_a)
    mm_per_count = math.pi * params.sprocket_diameter_mm / params.sprocket_encoder_cpr
    half = params.robot_length_mm / 2.0
    started = np.arange(len(t)) >= startup_end_index(counts, t, mm_per_count, target_mm_s)
    rows = []
    for seg in network.segments:
        inside = np.nonzero((pos >= seg.s_start_mm) & (pos < seg.s_end_mm))[0]
        if inside.size == 0:
            continue
        lo, hi = seg.s_start_mm + half, seg.s_end_mm - half
        steady_idx = (np.nonzero((pos >= lo) & (pos <= hi) & started)[0] if hi > lo
                      else inside[:0])
        steady = steady_idx.size >= 2
        idx = steady_idx if steady else inside
        i0, i1 = int(idx[0]), int(idx[-1])
        if i1 > i0:
            speeds = (counts[i1] - counts[i0]) * mm_per_count / (t[i1] - t[i0])
        else:
            speeds = np.full(3, math.nan)
        mu = orientation_deg - seg.plane_deg
        theory = np.asarray(kim_track_speeds(target_mm_s, network.pipe_inner_radius_mm,
                                             seg.radius_mm, mu))
        ape = np.abs(speeds - theory) / theory * 100.0
        window = comp[idx[0]:idx[-1] + 1]
        window = window[~np.isnan(window).any(axis=1)]
        rows.append({
            "name": seg.name,
            "kind": seg.kind,
            "t_start_s": round(float(t[inside[0]]), 3),
            "t_end_s": round(float(t[inside[-1]]), 3),
            "length_mm": round(seg.length_mm, 2),
            "mean_track_speed_mm_s": _per_track(speeds),
            "theory_track_speed_mm_s": _per_track(theory),
            "steady": steady,
            "window_s": [round(float(t[i0]), 3), round(float(t[i1]), 3)],
            "ape_percent": round(float(np.mean(ape)), 4),
            "ape_max_percent": round(float(np.max(ape)), 4),
            "max_abs_slip": _per_track(np.max(np.abs(slip[i0:i1 + 1]), axis=0)),
            "mean_compression_mm": _per_track(
                window.mean(axis=0) if window.size else np.full(3, math.nan)),
            "max_abs_current_a": round(float(np.nanmax(np.abs(current[i0:i1 + 1]), initial=0.0)),
                                       4),
        })
    return rows


def format_table(report: dict[str, Any], command: str = "inpipe run") -> str:
    """The report as the paper lays it out: a row per section, then the totals; the
    paper's own traverse time only for the paper's network."""
    head = (f"{command}: network {report['scenario']}, mu = {report['orientation_deg']:g} deg, "
            f"{report['differential']} differential, seed {report['seed']}")
    cols = (f"{'section':<11}{'kind':<9}{'t [s]':>14}  {'v_A':>7}{'v_B':>7}{'v_C':>7}  "
            f"{'th_A':>7}{'th_B':>7}{'th_C':>7}  {'APE %':>6}  {'max|slip|':>9}  "
            f"{'c_A':>5}{'c_B':>5}{'c_C':>5} mm")
    lines = [head, "", cols, "-" * len(cols)]
    for row in report["sections"]:
        v = row["mean_track_speed_mm_s"]
        th = row["theory_track_speed_mm_s"]
        c = row["mean_compression_mm"]
        slip = max(row["max_abs_slip"].values())
        mark = "" if row["steady"] else " *"
        lines.append(
            f"{row['name']:<11}{row['kind']:<9}{row['t_start_s']:>6.2f}-{row['t_end_s']:<7.2f}  "
            f"{v['A']:>7.2f}{v['B']:>7.2f}{v['C']:>7.2f}  "
            f"{th['A']:>7.2f}{th['B']:>7.2f}{th['C']:>7.2f}  {row['ape_percent']:>6.2f}  "
            f"{slip:>9.4f}  {c['A']:>5.2f}{c['B']:>5.2f}{c['C']:>5.2f}{mark}")
    lines.append("")
    if any(not r["steady"] for r in report["sections"]):
        lines.append("* not steady: the robot never lies wholly in this section; means over "
                     "the time its centre is in it")
    paper = f"; the paper quotes {PAPER_TRAVERSE_TIME_S} s" \
        if report["scenario"] == PAPER_NETWORK else ""
    lines.append(
        f"traverse time {report['traverse_time_s']:.2f} s, theory "
        f"{report['theory_traverse_time_s']:.2f} s "
        f"({report['traverse_time_error_percent']:+.2f} %"
        f"{paper}), travel {report['travel_mm']:.2f} mm")
    bus = report["bus"]
    lines.append(f"bus: {bus['frames']} frames, {bus['frames_per_s']:.1f} frames/s, "
                 f"{bus['load_percent_500k']:.1f} % of 500 kbit/s (worst-case stuffing)")
    lines.append(f"wall time {report['wall_time_s']:.2f} s, real-time factor "
                 f"{report['real_time_factor']:.1f}x, outcome {report['outcome']}")
    return "\n".join(lines)


def robot_frames_report(collector: ReportCollector, params: RobotParams,
                        target_mm_s: float) -> dict[str, Any]:
    """What a run on the robot's frames alone gives without truth: the mean track speeds
    from the sprocket encoders over the driving after start-up (the sections need the
    true position), and which figures need the simulation's truth frames."""
    ser = collector.series
    t = np.asarray(ser.time_s)
    counts = np.asarray(ser.counts, dtype=float)
    mm_per_count = math.pi * params.sprocket_diameter_mm / params.sprocket_encoder_cpr
    i0 = startup_end_index(counts, t, mm_per_count, target_mm_s)
    encoders: dict[str, Any] = {"window_s": None, "mean_track_speed_mm_s": None}
    if len(t) - i0 >= 2 and t[-1] > t[i0]:
        speeds = (counts[-1] - counts[i0]) * mm_per_count / (t[-1] - t[i0])
        encoders = {"window_s": [round(float(t[i0]), 3), round(float(t[-1]), 3)],
                    "mean_track_speed_mm_s": _per_track(speeds)}
    return {
        "robot_frames_only": True,
        "encoder_track_speeds": encoders,
        "needs_truth": {
            "sections": "section windows need the true position (SIM_TruthBody)",
            "max_abs_slip": "true slips (SIM_TruthSlip)",
            "estimation errors": "slip RMSE, distance error, NEES and latency need the "
                                 "true slips and position",
        },
    }


def format_realtime(report: dict[str, Any]) -> str:
    """The ``realtime`` section (wall clock) as two lines."""
    rt = report["realtime"]

    def three(values: dict[str, Any]) -> str:
        return " / ".join("-" if values[k] is None else f"{values[k]:.3f}"
                          for k in ("median", "p99", "max"))

    return (f"wall clock: motor command period jitter {three(rt['command_period_jitter_ms'])} "
            f"ms, latency {three(rt['command_latency_ms'])} ms (median / p99 / max)\n"
            f"  {rt['missed_commands']} periods without a new command, {rt['overruns']} "
            f"loop overruns, real-time scheduling "
            f"{'yes' if rt['realtime_scheduling'] else 'no'}, {rt['sim_sync_frames']} SIM_Sync")
