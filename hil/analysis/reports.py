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

#: ``schema_version`` of every JSON the tool writes (hil/schemas/, docs/json-outputs.md):
#: raised when a key is renamed or removed or changes type (a key added keeps it).
SCHEMA_VERSION = 1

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

    #: The section's name in the network file.
    name: str
    #: straight or bend.
    kind: str
    #: Simulated time [s] the robot's centre entered the section.
    t_start_s: float
    #: Simulated time [s] the robot's centre left it (or the run ended).
    t_end_s: float
    #: Length of the section along the pipe axis [mm].
    length_mm: float
    #: Mean track speed per track A, B, C over the window [mm/s], from the sprocket encoders.
    mean_track_speed_mm_s: PerTrack
    #: The track speeds Kim's kinematics give for the target body speed [mm/s].
    theory_track_speed_mm_s: PerTrack
    #: False: the robot never lies wholly in the section; means over the time its
    #: centre is in it.
    steady: bool
    #: Start and end [s] of the window the means are over.
    window_s: tuple[float, float]
    #: Mean over the tracks of |measured - theory| / theory [%].
    ape_percent: float
    #: Largest track's |measured - theory| / theory [%].
    ape_max_percent: float
    #: Largest |true slip| per track in the section (SIM_TruthSlip, a fraction; the DBC range ends
    #: at 3.2767).
    max_abs_slip: PerTrack
    #: Mean spring compression per module [mm].
    mean_compression_mm: PerTrack
    #: Largest |motor current| in the section [A].
    max_abs_current_a: float


@dataclass(frozen=True)
class BusFigures:
    #: Frames on the bus in the run.
    frames: int
    #: Frames per simulated second.
    frames_per_s: float
    #: Worst-case bus load (bit stuffing included) at the DBC's bit rate.
    load_percent_500k: float
    #: Frames per DBC message name.
    by_message: dict[str, int]


@dataclass(frozen=True)
class FirmwareFigures:
    #: The firmware's state at the end (FW_Heartbeat.State name).
    final_state: str
    #: Its latched fault at the end (FW_Heartbeat.Fault name; NONE).
    fault: str
    #: Frames the firmware refused (E2E, length, freshness checks).
    rejected_frames: int


@dataclass(frozen=True)
class SafetyFigures:
    """The plant's true motion: the fastest the body went, the furthest it went back."""

    #: Fastest true body speed along the pipe [mm/s].
    max_true_speed_mm_s: float
    #: Furthest the body went back below its furthest position [mm].
    max_reverse_mm: float


@dataclass(frozen=True)
class EncoderTrackSpeeds:
    """Mean track speeds from the sprocket encoders over the driving after start-up
    (None: fewer than two samples after it)."""

    #: Start and end [s] of the window.
    window_s: tuple[float, float] | None
    #: Mean track speed per track [mm/s].
    mean_track_speed_mm_s: PerTrack | None


@dataclass(frozen=True)
class RobotFramesFigures:
    """A run on the robot's frames alone (no SIM_* frame): what needs no truth."""

    #: True: the run had the robot's frames only.
    robot_frames_only: bool
    #: Mean track speeds from the sprocket encoders.
    encoder_track_speeds: EncoderTrackSpeeds
    #: The figures left out, and the truth frames each would need.
    needs_truth: dict[str, str]


@dataclass(frozen=True)
class FaultFigures:
    """A faulted run: what was injected, what got through, and how the firmware ended."""

    #: The fault plan's name.
    plan: str
    #: Whether the plan is meant to make the firmware stop the robot.
    stop_due: bool
    #: The plan's fault start [s, simulated].
    fault_start_s: float
    #: When the injector first acted [s] (null: never).
    first_injection_s: float | None
    #: Faults applied.
    injected: int
    #: Faults applied per kind of fault.
    injected_by_kind: dict[str, int]
    #: Frames the injector made (copies, altered frames, floods).
    injected_frames: int
    #: Of those, frames the receivers' checks accepted.
    injected_accepted: int
    #: Of those, accepted while the firmware was RUNNING.
    injected_accepted_driving: int
    #: Injected frames the receivers' checks refused.
    injected_rejected: int
    #: Genuine frames refused.
    collateral_rejected: int
    #: Frames the firmware refused.
    rejected_firmware: int
    #: Frames refused as stale (replayed or repeated counters).
    rejected_stale: int
    #: Frames the plant refused.
    rejected_plant: int
    #: Corrupted frames that passed every check (must be 0).
    corrupted_accepted: int
    #: When the firmware latched a fault [s] (null: never).
    fault_latched_s: float | None
    #: From the plan's fault start to the latched fault [s] (null: none).
    time_to_fault_s: float | None
    #: Fastest true body speed [mm/s].
    max_true_speed_mm_s: float
    #: Furthest the body went back [mm].
    max_reverse_mm: float
    #: Whether the robot moved while the firmware was not armed (must be false).
    drove_without_arm: bool
    #: DRIVE commands the power stage refused after its watchdog braked (a firmware
    #: driving on out of a brake, without a BRAKE and a fresh ARM).
    drive_after_brake: int
    #: When the firmware left RUNNING [s] (null: never).
    left_running_s: float | None
    #: The fault latched when the firmware left RUNNING.
    fault_at_stop: str
    #: From the plan's fault start to the firmware leaving RUNNING [s] (null: the plan is not meant
    #: to stop it, or it did not).
    time_to_safe_state_s: float | None
    #: From the last valid HOST_Command to the stop [s].
    since_last_host_command_s: float | None
    #: The firmware's state at the end.
    final_state: str
    #: Its fault at the end.
    final_fault: str


@dataclass(frozen=True)
class Provenance:
    """What the run ran with: the overridden and the full parameters, tool, DBC."""

    #: The robot parameters changed from the paper's (--param).
    robot_overrides: dict[str, Any]
    #: Every robot parameter the run used (sim_plant/params.py names and units).
    params: dict[str, Any]
    #: The inpipe version (and git commit where known).
    tool_version: str
    #: SHA-256 of the DBC the run used.
    dbc_sha256: str


# -- the estimation section ---------------------------------------------------------------
@dataclass(frozen=True)
class NoEstimates:
    """Fewer than two firmware estimates: nothing to compare."""

    #: Firmware estimates received.
    samples: int
    #: Whether the robot had its odometer wheel.
    odometer_wheel: bool


@dataclass(frozen=True)
class EstimatesWithoutTruth:
    """What the estimation section gives from the robot's frames alone (no SIM_Truth*
    frame on the bus): the firmware's own figures, and the names of those that need the
    truth."""

    #: Firmware estimates received.
    samples: int
    #: Whether the robot had its odometer wheel.
    odometer_wheel: bool
    #: The estimator's distance from its first estimate to its last [mm].
    estimated_distance_mm: float
    #: Its one-sigma distance uncertainty at the end [mm].
    final_distance_std_mm: float
    #: Its speed estimate at the end [mm/s].
    final_speed_mm_s: float
    #: Mean of the three sprocket encoders' distances.
    naive_distance_mm: float
    #: Share (0..1) of the estimates flagged valid, per track.
    slip_valid_fraction: PerTrack
    #: The figures left out, which need the SIM_Truth* frames.
    needs_truth: tuple[str, ...]


@dataclass(frozen=True)
class BendExitError:
    """Estimated minus true distance travelled at one bend's exit (None: never
    reached)."""

    #: The bend's name.
    segment: str
    #: Estimated minus true distance at its exit [mm].
    error_mm: float | None


@dataclass(frozen=True)
class MapEvent:
    """One map-matching event as FW_MapEvent announced it."""

    #: When FW_MapEvent announced it [s].
    time_s: float
    #: The event (FW_MapEvent.Event name).
    event: str
    #: The segment index it names.
    segment: int
    #: The distance correction applied [mm].
    correction_mm: float
    #: The one-sigma of the fix [mm].
    fix_std_mm: float
    #: The true position then [mm].
    true_position_mm: float


@dataclass(frozen=True)
class NetworkMapFigures:
    """Errors at the bend exits and the segment's correctness (a run with a network)."""

    #: Per bend: the distance error at its exit.
    distance_error_after_exit_mm: tuple[BendExitError, ...]
    #: Share in percent of the cycles from the first bend's end on whose FW_MapEstimate
    #: segment is the true one (None: no map estimate, or no bend).
    segment_correct_percent: float | None


@dataclass(frozen=True)
class MapMatchFigures:
    """The firmware's map matching (a run whose firmware sent FW_MapEstimate)."""

    #: Shares (0..1) of the estimates flagged map-matched / mismatched.
    map_matched_fraction: float
    #: Share (0..1) flagged mismatched.
    map_mismatch_fraction: float
    #: Every FW_MapEvent of the run.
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

    #: Firmware estimates compared with the truth.
    samples: int
    #: Whether the robot had its odometer wheel.
    odometer_wheel: bool
    #: RMSE of the slip estimate against the true slip per track, over its valid cycles (a
    #: fraction).
    slip_rmse: PerTrackOrNone
    #: Largest |estimated - true slip| per track over its valid cycles.
    slip_max_abs_error: PerTrackOrNone
    #: Share (0..1) of the estimates after start-up flagged valid, per track.
    slip_valid_fraction: PerTrack
    #: Share (0..1) of the estimates in which a slip common to all tracks was observable.
    common_mode_observable_fraction: float
    #: Per track: from the true slip's onset to the estimate's detection [s] (null: none).
    detection_latency_s: PerTrackOrNone
    #: Slip detections without a true slip.
    false_alarms: int
    #: Largest |true slip| per track.
    max_true_abs_slip: PerTrackOrNone
    #: True distance travelled from the first estimate to the last [mm].
    true_distance_mm: float
    #: The estimator's distance over the same [mm].
    estimated_distance_mm: float
    #: Its one-sigma distance uncertainty at the end [mm].
    final_distance_std_mm: float
    #: (estimated - true) / true distance [%] (signed; null: no distance).
    distance_error_percent: float | None
    #: Estimated - true distance [mm].
    distance_error_mm: float
    map: MapFigures = field(metadata=FLAT)
    #: Mean of the three sprocket encoders' distances, and its error.
    naive_distance_mm: float
    #: (naive - true) / true distance [%].
    naive_distance_error_percent: float | None
    #: Mean normalised estimation error squared (see nees_note).
    nees_mean: float | None
    #: What nees_mean is.
    nees_note: str = NEES_NOTE


#: The report's ``estimation`` section: by what was on the bus.
EstimationSection = NoEstimates | EstimatesWithoutTruth | EstimationFigures


# -- the realtime section -----------------------------------------------------------------
@dataclass(frozen=True)
class Percentiles:
    """Median, 99th percentile and largest value, in milliseconds (None: no values)."""

    #: Median [ms].
    median: float | None
    #: 99th percentile [ms].
    p99: float | None
    #: Largest [ms].
    max: float | None


@dataclass(frozen=True)
class LoopFigures:
    """A periodic loop on the wall clock: its periods, jitter (|actual period -
    nominal|) and overruns."""

    #: Periods the loop ran.
    periods: int
    #: Its nominal period [ms].
    period_ms: float
    #: |actual - nominal period| [ms].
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

    #: Whether its phase locked to the sensor frames.
    phase_locked: bool
    #: Times the phase was locked again after the sensor frames drifted off it.
    phase_relocks: int


@dataclass(frozen=True)
class PowerStageBrake:
    """A power-stage timeout: the last valid command and the brake, in seconds from the
    run's start."""

    #: The last valid motor command [s].
    last_command_s: float
    #: When the power stage braked [s].
    braked_s: float
    #: From the one to the other [ms].
    after_ms: float
    #: When the brake took effect: ``braked_s``, or later when the plant found the
    #: timeout only on catching up after a stall of its own.
    applied_s: float


@dataclass(frozen=True)
class CommandTimingFigures:
    """The motor commands as the plant saw them."""

    #: |interval between motor commands - period| [ms].
    command_period_jitter_ms: Percentiles
    #: From the period's first sensor frame to the command that follows it.
    command_latency_ms: Percentiles
    #: Sensor periods (after the first command) in which no new command arrived.
    missed_commands: int
    #: Motor commands the plant received.
    commands: int
    #: DRIVE commands the power stage refused after its watchdog had braked (before a
    #: BRAKE command re-enabled it): drive out of a brake without an ARM, refused.
    drive_commands_refused: int
    #: Every power-stage timeout brake.
    power_stage_brakes: tuple[PowerStageBrake, ...]


@dataclass(frozen=True)
class WallClockFigures:
    """The ``realtime`` section of a run on the wall clock (``--clock wall``)."""

    #: wall.
    clock: str = field(default="wall", init=False)
    #: The motor commands as the plant saw them.
    commands: CommandTimingFigures = field(metadata=FLAT)
    #: Overruns of all the loops together.
    overruns: int
    #: True when every node was granted SCHED_FIFO.
    realtime_scheduling: bool
    #: The scheduling the nodes were granted (SCHED_FIFO, or why not), each once.
    scheduling: tuple[str, ...]
    #: SIM_Sync frames on the bus during the run.
    sim_sync_frames: int
    #: The plant's loop.
    plant_loop: LoopFigures
    #: The firmware's loop (a firmware in this process).
    firmware_loop: FirmwareLoopFigures | None = field(default=None, metadata=OMITTED)
    #: The host's loop (a host in this process).
    host_loop: LoopFigures | None = field(default=None, metadata=OMITTED)
    #: The plant's start on the monotonic clock (a plant in its own process).
    t0_monotonic_s: float | None = field(default=None, metadata=OMITTED)


@dataclass(frozen=True)
class PacedLockstepFigures:
    """The ``realtime`` section of a lockstep plant paced on the wall clock
    (``inpipe plant --realtime``)."""

    #: The control period [ms].
    period_ms: float
    #: Lockstep cycles run.
    cycles: int
    #: |actual - nominal cycle period| [ms].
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
class HostMissionReport:
    """``inpipe host --mission --json``: the mission as the host saw it."""

    schema_version: int = field(default=SCHEMA_VERSION, init=False)
    mission: MissionReport


@dataclass(frozen=True)
class RunReport:
    """The report of one run. ``wall_time_s`` and ``real_time_factor`` (and
    ``realtime``) are its only wall-clock entries."""

    #: Version of this JSON's layout (hil/schemas/run-report.schema.json).
    schema_version: int = field(default=SCHEMA_VERSION, init=False)
    #: The network's name.
    scenario: str
    #: The network file it was read from (null: built in).
    network_file: str | None
    #: Rotation mu of the robot about the pipe axis [deg].
    orientation_deg: float
    #: three_output, cascade or locked.
    differential: str
    #: The run's random seed.
    seed: int
    #: How the run ended: completed, timeout, safe_stop, failed, or interrupted
    #: (SIGINT/SIGTERM: the report of what was recorded, docs/interrupted-runs.md).
    outcome: str
    #: The body speed the host asked for [mm/s].
    target_speed_mm_s: float
    #: From the drive's start to the run's end [s, simulated].
    traverse_time_s: float
    #: When the drive started [s]: the firmware entering RUNNING after its calibration hold.
    traverse_start_s: float
    #: The traverse time the kinematics give for the network at the target speed [s].
    theory_traverse_time_s: float
    #: (traverse - theory) / theory [%].
    traverse_time_error_percent: float
    #: Distance the robot's centre has to travel through the network [mm].
    travel_mm: float
    #: The centre's true position along the pipe at the end [mm].
    final_position_mm: float
    #: One row per network section, in order.
    sections: tuple[SectionRow, ...]
    #: The bus traffic.
    bus: BusFigures
    #: How the firmware ended.
    firmware: FirmwareFigures
    provenance: Provenance = field(metadata=FLAT)
    #: The estimator's figures; their keys depend on what was on the bus.
    estimation: EstimationSection
    robot_frames: RobotFramesFigures | None = field(metadata=FLAT)
    #: Simulated time of the run [s].
    sim_time_s: float
    #: Wall-clock time it took [s].
    wall_time_s: float
    #: sim_time_s / wall_time_s (null: no wall time).
    real_time_factor: float | None
    #: The plant's true motion (a faulted or safety-checked run).
    safety: SafetyFigures | None = field(default=None, metadata=OMITTED)
    #: A faulted run's figures (--faults).
    faults: FaultFigures | None = field(default=None, metadata=OMITTED)
    #: Why a run ended early (a multi-process plant whose firmware went silent).
    error: str | None = field(default=None, metadata=OMITTED)
    #: The wall clock's figures (--clock wall, inpipe plant --realtime).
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
    #: Slip detections without a true slip.
    false_alarms: int | None
    #: Mean NEES (1 for a consistent filter).
    nees_mean: float | None


@dataclass(frozen=True)
class CampaignRow:
    """One run of the fault campaign (``inpipe faults``); times are simulated seconds
    (definitions in :mod:`hil.faults.campaign`)."""

    #: Version of this JSON's layout (hil/schemas/faults.schema.json).
    schema_version: int = field(default=SCHEMA_VERSION, init=False)
    #: The fault plan.
    plan: str
    #: The run's seed.
    seed: int
    #: Faults applied (then: the frames the injector made, and what the receivers'
    #: checks did with them).
    injected: int
    #: Frames the injector made.
    injected_frames: int
    #: Of those, frames the receivers' checks accepted.
    injected_accepted: int
    #: Of those, accepted while RUNNING.
    injected_accepted_driving: int
    #: Injected frames refused.
    injected_rejected: int
    #: Genuine frames refused.
    collateral_rejected: int
    #: Frames refused by the firmware and by the plant.
    rejected: int
    #: Corrupted frames that passed every check (must be 0).
    corrupted_accepted: int
    #: completed, safe_stop, failed (the run broke a rule of its plan) or interrupted.
    outcome: str
    #: From the fault start to the latched fault [s] (null: none).
    time_to_fault_s: float | None
    #: From the plan's fault start to the firmware leaving RUNNING (None when the plan is
    #: not meant to stop the robot).
    time_to_safe_state_s: float | None
    #: Fastest true body speed [mm/s].
    max_true_speed_mm_s: float
    #: Furthest the body went back [mm].
    max_reverse_mm: float
    #: Whether the robot moved while not armed (must be false).
    drove_without_arm: bool
    #: |sprocket odometry - true distance| / true distance [%].
    odometry_distance_error_percent: float | None
    estimator: EstimatorColumns = field(metadata=FLAT)
    #: Mean APE over the steady sections.
    ape_percent: float | None
    #: The fault the firmware latched (NONE: none).
    fault: str
    #: The fault latched when the firmware left RUNNING.
    fault_at_stop: str
    #: Whether the plan is meant to stop the robot.
    stop_due: bool
    #: From the last valid HOST_Command to the stop [s].
    since_last_host_command_s: float | None
    #: Faults applied per kind.
    injected_by_kind: dict[str, int]
    #: Simulated time of the run [s].
    sim_time_s: float


# -- the replay ---------------------------------------------------------------------------
@dataclass(frozen=True)
class ReplayReport:
    """``inpipe replay --json``: a log's estimates recomputed by the firmware's
    estimator."""

    #: Version of this JSON's layout (hil/schemas/replay.schema.json).
    schema_version: int = field(default=SCHEMA_VERSION, init=False)
    #: True when every recomputed estimate frame equals the one in the log.
    identical: bool
    #: The estimation section of the recomputed estimates.
    estimation: EstimationSection
