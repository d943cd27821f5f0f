"""The report's typed sections serialise to the JSON they replaced: key order, flat
sections inlined, absent optional ones left out."""

from __future__ import annotations

from hil.analysis.reports import (
    BendExitError,
    CommandTimingFigures,
    EstimationFigures,
    LoopFigures,
    MapFigures,
    NetworkMapFigures,
    Percentiles,
    WallClockFigures,
    as_json,
)

NONE3 = Percentiles(None, None, None)


def _estimation(map_figures: MapFigures) -> EstimationFigures:
    track = {"A": 0.1, "B": 0.2, "C": 0.3}
    return EstimationFigures(
        samples=2, odometer_wheel=True, slip_rmse=dict(track), slip_max_abs_error=dict(track),
        slip_valid_fraction=dict(track), common_mode_observable_fraction=1.0,
        detection_latency_s={"A": None, "B": None, "C": None}, false_alarms=0,
        max_true_abs_slip=dict(track), true_distance_mm=10.0, estimated_distance_mm=10.1,
        final_distance_std_mm=0.5, distance_error_percent=1.0, distance_error_mm=0.1,
        map=map_figures, naive_distance_mm=9.0, naive_distance_error_percent=None,
        nees_mean=0.5)


def test_map_keys_sit_between_the_distance_error_and_the_naive_distance():
    out = as_json(_estimation(MapFigures(
        NetworkMapFigures((BendExitError("bend", None),), None), None)))
    keys = list(out)
    at = keys.index("distance_error_mm")
    assert keys[at + 1:at + 4] == ["distance_error_after_exit_mm",
                                   "segment_correct_percent", "naive_distance_mm"]
    assert keys[-1] == "nees_note"
    assert "map" not in keys and "map_events" not in keys  # flat; no matching: left out
    assert out["distance_error_after_exit_mm"] == [{"segment": "bend", "error_mm": None}]
    assert out["segment_correct_percent"] is None  # a value, not an absent part
    assert out["naive_distance_error_percent"] is None


def test_wall_clock_section_opens_with_the_clock_and_leaves_out_absent_loops():
    loop = LoopFigures(periods=3, period_ms=20.0, period_jitter_ms=NONE3, overruns=1,
                       skipped=0, worst_late_ms=21.0)
    rt = WallClockFigures(
        commands=CommandTimingFigures(NONE3, NONE3, missed_commands=0, commands=3,
                                      drive_commands_refused=0, power_stage_brakes=()),
        overruns=1, realtime_scheduling=False, scheduling=("not requested",),
        sim_sync_frames=0, plant_loop=loop, t0_monotonic_s=12.5)
    out = as_json(rt)
    assert list(out) == ["clock", "command_period_jitter_ms", "command_latency_ms",
                         "missed_commands", "commands", "drive_commands_refused",
                         "power_stage_brakes", "overruns",
                         "realtime_scheduling", "scheduling", "sim_sync_frames",
                         "plant_loop", "t0_monotonic_s"]
    assert out["clock"] == "wall" and out["power_stage_brakes"] == []
    assert out["plant_loop"]["period_jitter_ms"] == {"median": None, "p99": None, "max": None}
