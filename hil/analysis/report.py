"""The run report, computed from the frames on the bus (truth frames included).

Per pipe section: mean track speeds from the sprocket encoder counts, Kim's theoretical
speeds, APE, largest true slip, mean spring compressions, largest motor current. Means
are taken over the part of the section where the whole robot length is inside it
("steady"); a section too short for that gets its means over the time the robot's centre
is in it and ``steady: false``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.analysis.estimation import estimation_metrics
from hil.analysis.provenance import report_provenance
from hil.analysis.reports import (
    BusFigures,
    EncoderTrackSpeeds,
    FirmwareFigures,
    Percentiles,
    RobotFramesFigures,
    RunReport,
    SectionRow,
    WallClockFigures,
)
from hil.analysis.series import ReportCollector
from sim_plant.geometry import kim_track_speeds
from sim_plant.network import Network
from sim_plant.params import TRACKS, RobotParams

if TYPE_CHECKING:
    from hil.scenario import FirmwareOutcome, RunSetup, Scenario

#: The network of the paper's scenario (the traverse time above is for it alone).
PAPER_NETWORK = "paper"
PAPER_TRAVERSE_TIME_S = 60.04  # the paper's own figure (3016.49 mm / 50.24 mm/s)


def _per_track(values: Any) -> dict[str, float]:
    return {name: round(float(v), 4) for name, v in zip(TRACKS, values, strict=True)}


def section_rows(collector: ReportCollector, network: Network, params: RobotParams,
                 orientation_deg: float, target_mm_s: float) -> list[SectionRow]:
    mm_per_count = params.sprocket_mm_per_count
    rows = []
    for sec in collector.sections():
        seg = network.segments[sec.index]
        inside = sec.inside
        steady = sec.steady.count >= 2 and sec.steady_figures is not None
        span, figures = (sec.steady, sec.steady_figures) if steady else \
            (inside, sec.inside_figures)
        assert figures is not None and span.first is not None and span.last is not None
        assert inside.first is not None and inside.last is not None
        first, last = span.first, span.last
        if span.last_i > span.first_i:
            speeds = (np.asarray(last.counts, dtype=float) -
                      np.asarray(first.counts, dtype=float)) * mm_per_count / \
                (last.time_s - first.time_s)
        else:
            speeds = np.full(3, math.nan)
        mu = orientation_deg - seg.plane_deg
        theory = np.asarray(kim_track_speeds(target_mm_s, network.pipe_inner_radius_mm,
                                             seg.radius_mm, mu))
        ape = np.abs(speeds - theory) / theory * 100.0
        rows.append(SectionRow(
            name=seg.name,
            kind=seg.kind,
            t_start_s=round(float(inside.first.time_s), 3),
            t_end_s=round(float(inside.last.time_s), 3),
            length_mm=round(seg.length_mm, 2),
            mean_track_speed_mm_s=_per_track(speeds),
            theory_track_speed_mm_s=_per_track(theory),
            steady=steady,
            window_s=(round(float(first.time_s), 3), round(float(last.time_s), 3)),
            ape_percent=round(float(np.mean(ape)), 4),
            ape_max_percent=round(float(np.max(ape)), 4),
            max_abs_slip=_per_track(figures.max_abs_slip),
            mean_compression_mm=_per_track(figures.mean_compression_mm),
            max_abs_current_a=round(float(figures.max_abs_current_a), 4),
        ))
    return rows


def format_table(report: RunReport, command: str = "inpipe run") -> str:
    """The report as the paper lays it out: a row per section, then the totals; the
    paper's own traverse time only for the paper's network."""
    head = (f"{command}: network {report.scenario}, mu = {report.orientation_deg:g} deg, "
            f"{report.differential} differential, seed {report.seed}")
    cols = (f"{'section':<11}{'kind':<9}{'t [s]':>14}  {'v_A':>7}{'v_B':>7}{'v_C':>7}  "
            f"{'th_A':>7}{'th_B':>7}{'th_C':>7}  {'APE %':>6}  {'max|slip|':>9}  "
            f"{'c_A':>5}{'c_B':>5}{'c_C':>5} mm")
    lines = [head, "", cols, "-" * len(cols)]
    for row in report.sections:
        v = row.mean_track_speed_mm_s
        th = row.theory_track_speed_mm_s
        c = row.mean_compression_mm
        slip = max(row.max_abs_slip.values())
        mark = "" if row.steady else " *"
        lines.append(
            f"{row.name:<11}{row.kind:<9}{row.t_start_s:>6.2f}-{row.t_end_s:<7.2f}  "
            f"{v['A']:>7.2f}{v['B']:>7.2f}{v['C']:>7.2f}  "
            f"{th['A']:>7.2f}{th['B']:>7.2f}{th['C']:>7.2f}  {row.ape_percent:>6.2f}  "
            f"{slip:>9.4f}  {c['A']:>5.2f}{c['B']:>5.2f}{c['C']:>5.2f}{mark}")
    lines.append("")
    if any(not r.steady for r in report.sections):
        lines.append("* not steady: the robot never lies wholly in this section; means over "
                     "the time its centre is in it")
    paper = f"; the paper quotes {PAPER_TRAVERSE_TIME_S} s" \
        if report.scenario == PAPER_NETWORK else ""
    lines.append(
        f"traverse time {report.traverse_time_s:.2f} s, theory "
        f"{report.theory_traverse_time_s:.2f} s "
        f"({report.traverse_time_error_percent:+.2f} %"
        f"{paper}), travel {report.travel_mm:.2f} mm")
    bus = report.bus
    lines.append(f"bus: {bus.frames} frames, {bus.frames_per_s:.1f} frames/s, "
                 f"{bus.load_percent_500k:.1f} % of 500 kbit/s (worst-case stuffing)")
    lines.append(f"wall time {report.wall_time_s:.2f} s, real-time factor "
                 f"{report.real_time_factor:.1f}x, outcome {report.outcome}")
    return "\n".join(lines)


def robot_frames_report(collector: ReportCollector, params: RobotParams,
                        target_mm_s: float) -> RobotFramesFigures:
    """What a run on the robot's frames alone gives without truth: the mean track speeds
    from the sprocket encoders over the driving after start-up (the sections need the
    true position), and which figures need the simulation's truth frames."""
    first, last = collector.startup_sample, collector.last
    mm_per_count = params.sprocket_mm_per_count
    encoders = EncoderTrackSpeeds(window_s=None, mean_track_speed_mm_s=None)
    if first is not None and last is not None and last is not first and \
            last.time_s > first.time_s:
        speeds = (np.asarray(last.counts, dtype=float) -
                  np.asarray(first.counts, dtype=float)) * mm_per_count / \
            (last.time_s - first.time_s)
        encoders = EncoderTrackSpeeds(
            window_s=(round(float(first.time_s), 3), round(float(last.time_s), 3)),
            mean_track_speed_mm_s=_per_track(speeds))
    return RobotFramesFigures(
        robot_frames_only=True,
        encoder_track_speeds=encoders,
        needs_truth={
            "sections": "section windows need the true position (SIM_TruthBody)",
            "max_abs_slip": "true slips (SIM_TruthSlip)",
            "estimation errors": "slip RMSE, distance error, NEES and latency need the "
                                 "true slips and position",
        },
    )


def format_realtime(rt: WallClockFigures) -> str:
    """The ``realtime`` section of a run on the wall clock as two lines."""

    def three(values: Percentiles) -> str:
        return " / ".join("-" if v is None else f"{v:.3f}"
                          for v in (values.median, values.p99, values.max))

    commands = rt.commands
    return (f"wall clock: motor command period jitter "
            f"{three(commands.command_period_jitter_ms)} "
            f"ms, latency {three(commands.command_latency_ms)} ms (median / p99 / max)\n"
            f"  {commands.missed_commands} periods without a new command, {rt.overruns} "
            f"loop overruns, real-time scheduling "
            f"{'yes' if rt.realtime_scheduling else 'no'}, {rt.sim_sync_frames} SIM_Sync")


def build_report(scenario: Scenario, setup: RunSetup, outcome: str,
                 first_command_s: float | None, firmware: FirmwareOutcome,
                 wall: float, **sections: Any) -> RunReport:
    """The report, from the recorded frames; ``wall_time_s`` and ``real_time_factor``
    are its only wall-clock entries. ``sections``: the runner's own (``safety``,
    ``faults``, ``error``, ``realtime``)."""
    network, params, plant = setup.network, setup.params, setup.plant
    collector, estimation = setup.collector, setup.estimation
    travel, theory_time = setup.limits.travel_mm, setup.limits.theory_time_s
    # the traverse runs from the cycle the firmware entered RUNNING (its first drive
    # command, after the standstill calibration hold), else from the first speed command
    start = collector.drive_start_s if collector.drive_start_s is not None else \
        (first_command_s or 0.0)
    traverse = plant.time_s - start
    sim_time = plant.time_s
    return RunReport(
        scenario=network.name,
        network_file=str(network.source) if network.source else None,
        orientation_deg=scenario.orientation_deg,
        differential=scenario.differential,
        seed=scenario.seed,
        outcome=outcome,
        target_speed_mm_s=round(scenario.target, 4),
        traverse_time_s=round(traverse, 3),
        traverse_start_s=round(start, 3),
        theory_traverse_time_s=round(theory_time, 3),
        traverse_time_error_percent=round((traverse - theory_time) / theory_time * 100.0, 3),
        travel_mm=round(travel, 2),
        final_position_mm=round(plant.state.position_mm, 2),
        sections=tuple(section_rows(collector, network, params, scenario.orientation_deg,
                                    scenario.target)),
        bus=BusFigures(
            frames=collector.frames,
            frames_per_s=round(collector.frames / sim_time, 2) if sim_time else 0.0,
            load_percent_500k=round(collector.bits / sim_time / setup.codec.bitrate * 100.0,
                                    3) if sim_time else 0.0,
            by_message=dict(sorted(collector.by_name.items()))),
        firmware=FirmwareFigures(final_state=firmware.state.value,
                                 fault=firmware.fault.value,
                                 rejected_frames=firmware.counters.rejected),
        provenance=report_provenance(params, setup.codec.path),
        estimation=estimation_metrics(estimation),
        robot_frames=robot_frames_report(collector, params, scenario.target)
        if scenario.robot_frames_only else None,
        sim_time_s=round(sim_time, 3),
        wall_time_s=round(wall, 3),
        real_time_factor=round(sim_time / wall, 2) if wall > 0 else None,
        **sections,
    )
