"""The run report as typed, frozen dataclasses: the contract between the runners, the
command line, the campaign, the studies and the scripts. :meth:`RunReport.to_json` gives
the JSON report (``inpipe run --json``), key for key and in the same order.

The ``estimation`` and ``realtime`` sections stay JSON mappings: their keys depend on
what was on the bus (truth frames, the map, the wheel) and are documented where they
are computed (:mod:`hil.analysis.estimation`, :mod:`hil.runners.wallclock`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

PerTrack = dict[str, float]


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
class RobotFramesFigures:
    """A run on the robot's frames alone (no SIM_* frame): what needs no truth."""

    robot_frames_only: bool
    encoder_track_speeds: dict[str, Any]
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


#: Sections written into the report's top level rather than under their own key.
_FLAT = ("provenance", "robot_frames")
#: Sections left out of the JSON when a run has none.
_OPTIONAL = ("robot_frames", "safety", "faults", "error", "realtime")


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
    provenance: Provenance
    estimation: dict[str, Any]
    robot_frames: RobotFramesFigures | None
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float | None
    safety: SafetyFigures | None = None
    faults: FaultFigures | None = None
    #: Why a run ended early (a multi-process plant whose firmware went silent).
    error: str | None = None
    realtime: dict[str, Any] | None = None

    def to_json(self) -> dict[str, Any]:
        """The JSON report: every section, in field order, flat ones inlined, absent
        optional ones left out."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in _OPTIONAL:
                continue
            if f.name in _FLAT:
                out.update(_plain(value))
            else:
                out[f.name] = _plain(value)
        return out

    @property
    def completed(self) -> bool:
        return self.outcome == "completed"


def _plain(value: Any) -> Any:
    """Dataclasses as dicts, tuples as lists (what ``json`` writes either way)."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value
