"""The run report as typed, frozen dataclasses: the contract between the runners, the
command line, the campaign, the studies and the scripts. :meth:`RunReport.to_json` gives
the JSON report (``inpipe run --json``), key for key and in the same order; :func:`as_json`
does the same for any section (and for a campaign row).

A section whose keys depend on what was on the bus is a union of dataclasses: the
``estimation`` section (truth frames, the map, the wheel: :data:`EstimationSection`,
computed in :mod:`hil.analysis.estimation`) and the ``realtime`` one (the wall clock or
the paced lockstep: :data:`RealtimeSection`, :mod:`hil.runners.wallclock`). A field marked
:data:`FLAT` has its keys written into its parent's; one marked :data:`OMITTED` is left
out of the JSON while it is None.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

PerTrack = dict[str, float]
#: Per track, None where there was nothing to compute it from.
PerTrackOrNone = dict[str, float | None]

_JSON = "json"
#: ``field(metadata=FLAT)``: a section whose keys go into its parent's JSON object
#: (nothing while it is None).
FLAT = {_JSON: "flat"}
#: ``field(default=None, metadata=OMITTED)``: a field left out of the JSON while None.
OMITTED = {_JSON: "omitted"}


@dataclass(frozen=True)
class SectionRow:
    """One pipe section: means over its steady window (the whole robot inside it)."""

    name: str
    kind: str
    t_start_s: float
    t_end_s: float
    length_mm: float
    mean_track_speed_mm_s: PerTrack
    theory_track_speed_mm_s: PerTrack
    #: False: the robot never lies wholly in the section; means over the time its
    #: centre is in it.
    steady: bool
    window_s: tuple[float, float]
    ape_percent: float
    ape_max_percent: float
    max_abs_slip: PerTrack
    mean_compression_mm: PerTrack
    max_abs_current_a: float


@dataclass(frozen=True)
class BusFigures:
    frames: int
    frames_per_s: float
    #: Worst-case bus load (bit stuffing included) at the DBC's bit rate.
    load_percent_500k: float
    by_message: dict[str, int]


@dataclass(frozen=True)
class FirmwareFigures:
    final_state: str
    fault: str
    rejected_frames: int


@dataclass(frozen=True)
class SafetyFigures:
    """The plant's true motion: the fastest the body went, the furthest it went back."""

    max_true_speed_mm_s: float
    max_reverse_mm: float


@dataclass(frozen=True)
class EncoderTrackSpeeds:
    """Mean track speeds from the sprocket encoders over the driving after start-up
    (None: fewer than two samples after it)."""

    window_s: tuple[float, float] | None
    mean_track_speed_mm_s: PerTrack | None


@dataclass(frozen=True)
class RobotFramesFigures:
    """A run on the robot's frames alone (no SIM_* frame): what needs no truth."""

    robot_frames_only: bool
    encoder_track_speeds: EncoderTrackSpeeds
    #: The figures left out, and the truth frames each would need.
    needs_truth: dict[str, str]


@dataclass(frozen=True)
class FaultFigures:
    """A faulted run: what was injected, what got through, and how the firmware ended."""

    plan: str
    stop_due: bool
    fault_start_s: float
    first_injection_s: float | None
    injected: int
    injected_by_kind: dict[str, int]
    injected_frames: int
    injected_accepted: int
    injected_accepted_driving: int
    injected_rejected: int
    collateral_rejected: int
    rejected_firmware: int
    rejected_stale: int
    rejected_plant: int
    corrupted_accepted: int
    fault_latched_s: float | None
    time_to_fault_s: float | None
    max_true_speed_mm_s: float
    max_reverse_mm: float
    drove_without_arm: bool
    #: DRIVE commands the power stage refused after its watchdog braked (a firmware
    #: driving on out of a brake, without a BRAKE and a fresh ARM).
    drive_after_brake: int
    left_running_s: float | None
    fault_at_stop: str
    time_to_safe_state_s: float | None
    since_last_host_command_s: float | None
    final_state: str
    final_fault: str


@dataclass(frozen=True)
class Provenance:
    """What the run ran with: the overridden and the full parameters, tool, DBC."""

    robot_overrides: dict[str, Any]
    params: dict[str, Any]
    tool_version: str
    dbc_sha256: str


# -- the estimation section ---------------------------------------------------------------
@dataclass(frozen=True)
class NoEstimates:
    """Fewer than two firmware estimates: nothing to compare."""

    samples: int
    odometer_wheel: bool


@dataclass(frozen=True)
class EstimatesWithoutTruth:
    """What the estimation section gives from the robot's frames alone (no SIM_Truth*
    frame on the bus): the firmware's own figures, and the names of those that need the
    truth."""

    samples: int
    odometer_wheel: bool
    estimated_distance_mm: float
    final_distance_std_mm: float
    final_speed_mm_s: float
    #: Mean of the three sprocket encoders' distances.
    naive_distance_mm: float
    #: Share (0..1) of the estimates flagged valid, per track.
    slip_valid_fraction: PerTrack
    needs_truth: tuple[str, ...]


@dataclass(frozen=True)
class BendExitError:
    """Estimated minus true distance travelled at one bend's exit (None: never
    reached)."""

    segment: str
    error_mm: float | None


@dataclass(frozen=True)
class MapEvent:
    """One map-matching event as FW_MapEvent announced it."""

    time_s: float
    event: str
    segment: int
    correction_mm: float
    fix_std_mm: float
    true_position_mm: float


@dataclass(frozen=True)
class NetworkMapFigures:
    """Errors at the bend exits and the segment's correctness (a run with a network)."""

    distance_error_after_exit_mm: tuple[BendExitError, ...]
    #: Share in percent of the cycles from the first bend's end on whose FW_MapEstimate
    #: segment is the true one (None: no map estimate, or no bend).
    segment_correct_percent: float | None


@dataclass(frozen=True)
class MapMatchFigures:
    """The firmware's map matching (a run whose firmware sent FW_MapEstimate)."""

    #: Shares (0..1) of the estimates flagged map-matched / mismatched.
    map_matched_fraction: float
    map_mismatch_fraction: float
    map_events: tuple[MapEvent, ...]


@dataclass(frozen=True)
class MapFigures:
    """The map part of the estimation section; each part only when it applies."""

    network: NetworkMapFigures | None = field(metadata=FLAT)
    matching: MapMatchFigures | None = field(metadata=FLAT)


#: What ``nees_mean`` is.
NEES_NOTE = ("mean over valid samples and tracks of ((est - true) / std)^2; "
             "1 for a consistent filter")


@dataclass(frozen=True)
class EstimationFigures:
    """The estimator against the truth frames (definitions in
    :mod:`hil.analysis.estimation`). Slips are fractions; distances from the first
    estimate to the last."""

    samples: int
    odometer_wheel: bool
    slip_rmse: PerTrackOrNone
    slip_max_abs_error: PerTrackOrNone
    #: Share (0..1) of the estimates after start-up flagged valid, per track.
    slip_valid_fraction: PerTrack
    common_mode_observable_fraction: float
    detection_latency_s: PerTrackOrNone
    false_alarms: int
    max_true_abs_slip: PerTrackOrNone
    true_distance_mm: float
    estimated_distance_mm: float
    final_distance_std_mm: float
    distance_error_percent: float | None
    distance_error_mm: float
    map: MapFigures = field(metadata=FLAT)
    #: Mean of the three sprocket encoders' distances, and its error.
    naive_distance_mm: float
    naive_distance_error_percent: float | None
    nees_mean: float | None
    nees_note: str = NEES_NOTE


#: The report's ``estimation`` section: by what was on the bus.
EstimationSection = NoEstimates | EstimatesWithoutTruth | EstimationFigures


# -- the realtime section -----------------------------------------------------------------
@dataclass(frozen=True)
class Percentiles:
    """Median, 99th percentile and largest value, in milliseconds (None: no values)."""

    median: float | None
    p99: float | None
    max: float | None


@dataclass(frozen=True)
class LoopFigures:
    """A periodic loop on the wall clock: its periods, jitter (|actual period -
    nominal|) and overruns."""

    periods: int
    period_ms: float
    period_jitter_ms: Percentiles
    #: Periods whose work began after the loop's next deadline had already passed.
    overruns: int
    #: Deadlines skipped because the loop was more than a period late.
    skipped: int
    #: The worst overrun: how late, after its deadline, a period's work began.
    worst_late_ms: float


@dataclass(frozen=True)
class FirmwareLoopFigures(LoopFigures):
    """The firmware's loop, and whether its phase locked to the sensor frames."""

    phase_locked: bool
    #: Times the phase was locked again after the sensor frames drifted off it.
    phase_relocks: int


@dataclass(frozen=True)
class PowerStageBrake:
    """A power-stage timeout: the last valid command and the brake, in seconds from the
    run's start."""

    last_command_s: float
    braked_s: float
    after_ms: float
    #: When the brake took effect: ``braked_s``, or later when the plant found the
    #: timeout only on catching up after a stall of its own.
    applied_s: float


@dataclass(frozen=True)
class CommandTimingFigures:
    """The motor commands as the plant saw them."""

    command_period_jitter_ms: Percentiles
    #: From the period's first sensor frame to the command that follows it.
    command_latency_ms: Percentiles
    #: Sensor periods (after the first command) in which no new command arrived.
    missed_commands: int
    commands: int
    #: DRIVE commands the power stage refused after its watchdog had braked (before a
    #: BRAKE command re-enabled it): drive out of a brake without an ARM, refused.
    drive_commands_refused: int
    power_stage_brakes: tuple[PowerStageBrake, ...]


@dataclass(frozen=True)
class WallClockFigures:
    """The ``realtime`` section of a run on the wall clock (``--clock wall``)."""

    clock: str = field(default="wall", init=False)
    commands: CommandTimingFigures = field(metadata=FLAT)
    #: Overruns of all the loops together.
    overruns: int
    #: True when every node was granted SCHED_FIFO.
    realtime_scheduling: bool
    scheduling: tuple[str, ...]
    sim_sync_frames: int
    plant_loop: LoopFigures
    firmware_loop: FirmwareLoopFigures | None = field(default=None, metadata=OMITTED)
    host_loop: LoopFigures | None = field(default=None, metadata=OMITTED)
    #: The plant's start on the monotonic clock (a plant in its own process).
    t0_monotonic_s: float | None = field(default=None, metadata=OMITTED)


@dataclass(frozen=True)
class PacedLockstepFigures:
    """The ``realtime`` section of a lockstep plant paced on the wall clock
    (``inpipe plant --realtime``)."""

    period_ms: float
    cycles: int
    period_jitter_ms: Percentiles
    #: Cycles that ended after their period's end.
    deadline_misses: int


#: The report's ``realtime`` section.
RealtimeSection = WallClockFigures | PacedLockstepFigures


@dataclass(frozen=True)
class StepOutcome:
    """One mission step's outcome (hil.mission). ``status``: "reached" (a move, settled),
    "done" (a wait or a speed), "aborted" (a fault, named in ``fault``, or "DISARM"),
    "skipped" (after an abort) or "not_run" (the run ended first). Positions are the
    robot centre's along the network in mm: ``position_mm`` the firmware's estimate the
    host drove on, ``true_position_mm`` the simulator's truth (None on a robot); times
    in seconds of the host's clock."""

    step: int
    action: str
    value: float
    status: str
    goal_mm: float | None
    started_s: float | None
    ended_s: float | None
    position_mm: float | None
    true_position_mm: float | None
    fault: str


@dataclass(frozen=True)
class MissionReport:
    """The ``mission`` section: the mission file and every step's outcome."""

    file: str
    outcome: str
    aborted_by: str | None
    started_s: float | None
    ended_s: float | None
    steps: tuple[StepOutcome, ...]


@dataclass(frozen=True)
class RunReport:
    """The report of one run. ``wall_time_s`` and ``real_time_factor`` (and
    ``realtime``) are its only wall-clock entries."""

    scenario: str
    network_file: str | None
    orientation_deg: float
    differential: str
    seed: int
    outcome: str
    target_speed_mm_s: float
    traverse_time_s: float
    traverse_start_s: float
    theory_traverse_time_s: float
    traverse_time_error_percent: float
    travel_mm: float
    final_position_mm: float
    sections: tuple[SectionRow, ...]
    bus: BusFigures
    firmware: FirmwareFigures
    provenance: Provenance = field(metadata=FLAT)
    estimation: EstimationSection
    robot_frames: RobotFramesFigures | None = field(metadata=FLAT)
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float | None
    safety: SafetyFigures | None = field(default=None, metadata=OMITTED)
    faults: FaultFigures | None = field(default=None, metadata=OMITTED)
    #: Why a run ended early (a multi-process plant whose firmware went silent).
    error: str | None = field(default=None, metadata=OMITTED)
    realtime: RealtimeSection | None = field(default=None, metadata=OMITTED)
    #: The mission's steps (``--mission``); omitted without a mission.
    mission: MissionReport | None = field(default=None, metadata=OMITTED)

    def to_json(self) -> dict[str, Any]:
        """The JSON report: every section, in field order, flat ones inlined, absent
        optional ones left out."""
        out: dict[str, Any] = as_json(self)
        return out

    @property
    def completed(self) -> bool:
        return self.outcome == "completed"


def as_json(value: Any) -> Any:
    """Dataclasses as dicts in field order (:data:`FLAT` fields inlined, :data:`OMITTED`
    ones left out while None), tuples as lists (what ``json`` writes either way)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        for f in dataclasses.fields(value):
            item = getattr(value, f.name)
            how = f.metadata.get(_JSON)
            if item is None and how is not None:
                continue
            if how == "flat":
                out.update(as_json(item))
            else:
                out[f.name] = as_json(item)
        return out
    if isinstance(value, tuple | list):
        return [as_json(v) for v in value]
    if isinstance(value, dict):
        return {k: as_json(v) for k, v in value.items()}
    return value


# -- the fault campaign -------------------------------------------------------------------
@dataclass(frozen=True)
class EstimatorColumns:
    """The estimator's figures in a campaign row (None: the run had no estimate, or no
    truth to compare it with)."""

    #: The estimator's distance error (not the sprocket odometry's), in percent.
    estimator_distance_error_percent: float | None
    #: The worst track's slip RMSE over its valid cycles (None: no track ever valid).
    slip_rmse_max: float | None
    false_alarms: int | None
    nees_mean: float | None


@dataclass(frozen=True)
class CampaignRow:
    """One run of the fault campaign (``inpipe faults``); times are simulated seconds
    (definitions in :mod:`hil.faults.campaign`)."""

    plan: str
    seed: int
    #: Faults applied, frames the injector made, and what the receivers' checks did
    #: with them.
    injected: int
    injected_frames: int
    injected_accepted: int
    injected_accepted_driving: int
    injected_rejected: int
    #: Genuine frames refused.
    collateral_rejected: int
    #: Frames refused by the firmware and by the plant.
    rejected: int
    corrupted_accepted: int
    #: completed, safe_stop, or failed (the run broke a rule of its plan).
    outcome: str
    time_to_fault_s: float | None
    #: From the plan's fault start to the firmware leaving RUNNING (None when the plan is
    #: not meant to stop the robot).
    time_to_safe_state_s: float | None
    max_true_speed_mm_s: float
    max_reverse_mm: float
    drove_without_arm: bool
    odometry_distance_error_percent: float | None
    estimator: EstimatorColumns = field(metadata=FLAT)
    #: Mean APE over the steady sections.
    ape_percent: float | None
    fault: str
    fault_at_stop: str
    stop_due: bool
    since_last_host_command_s: float | None
    injected_by_kind: dict[str, int]
    sim_time_s: float
