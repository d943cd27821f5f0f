"""The fault campaign: one traverse per fault plan, a row of figures per run
(:class:`hil.analysis.reports.CampaignRow`; ``inpipe faults --json`` writes the rows).

All times are simulated. ``time_to_safe_state_s`` runs from the plan's fault start to
the firmware leaving RUNNING (null when the plan is not meant to stop the robot);
``odometry_distance_error_percent`` compares the distance the sprocket encoders report
(mean of the three tracks) with the true distance travelled (the estimator's own
distance is in the report's ``estimation`` section). ``injected_accepted`` and
``injected_rejected`` count the frames the injector made (copies, altered frames,
floods) by what the receivers' checks did with them; ``collateral_rejected`` counts
genuine frames refused.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from dbc import Codec, load_codec
from hil.analysis.estimation import CAMPAIGN_COLUMNS, campaign_columns
from hil.analysis.reports import CampaignRow, RunReport
from hil.faults.plan import FaultPlan, with_start
from hil.runners.lockstep import run_lockstep
from hil.scenario import RunResult, Scenario

COLUMNS = ("plan", "seed", "injected", "injected_accepted", "injected_accepted_driving",
           "injected_rejected",
           "collateral_rejected", "corrupted_accepted", "outcome", "fault", "time_to_fault_s",
           "time_to_safe_state_s", "max_true_speed_mm_s", "max_reverse_mm",
           "drove_without_arm", "odometry_distance_error_percent", *CAMPAIGN_COLUMNS)
HEADER = ("plan", "seed", "injected", "inj ok", "ok driving", "inj rej", "collateral",
          "corrupt ok", "outcome",
          "fault", "t fault [s]", "t safe [s]", "max v [mm/s]", "reverse [mm]",
          "no-ARM drive", "odo err %", "est err %", "slip RMSE max", "false alarms",
          "NEES")


def mean_ape(report: RunReport) -> float | None:
    """Mean APE over the steady sections (None when there are none)."""
    values = [s.ape_percent for s in report.sections if s.steady]
    return round(float(np.mean(values)), 4) if values else None


def odometry_distance_error_percent(result: RunResult, scenario: Scenario) -> float | None:
    """|sprocket-encoder odometry (mean of the three tracks) - true distance| in %."""
    first, last = result.collector.first, result.collector.last
    if first is None or last is None or result.collector.samples < 2:
        return None
    mm_per_count = scenario.params.sprocket_mm_per_count
    moved = np.asarray(last.counts, dtype=float) - np.asarray(first.counts, dtype=float)
    odometry = float(moved.mean() * mm_per_count)
    truth = last.position_mm - first.position_mm
    if abs(truth) < 1.0:
        return None
    return round(abs(odometry - truth) / abs(truth) * 100.0, 4)


def row_for(plan: FaultPlan, result: RunResult, scenario: Scenario) -> CampaignRow:
    report = result.report
    f = report.faults
    if f is None:
        raise ValueError("row_for: the run had no fault plan")
    stopped = report.outcome == "safe_stop"
    if report.outcome == "interrupted":  # SIGINT/SIGTERM: judged on nothing
        outcome = "interrupted"
    elif f.corrupted_accepted > 0 or report.outcome not in ("completed", "safe_stop") \
            or (plan.stop_due and not stopped) or f.drove_without_arm or \
            f.drive_after_brake > 0:
        outcome = "failed"
    else:
        outcome = "safe_stop" if stopped else "completed"
    return CampaignRow(
        plan=plan.name,
        seed=scenario.seed,
        injected=f.injected,
        injected_frames=f.injected_frames,
        injected_accepted=f.injected_accepted,
        injected_accepted_driving=f.injected_accepted_driving,
        injected_rejected=f.injected_rejected,
        collateral_rejected=f.collateral_rejected,
        rejected=f.rejected_firmware + f.rejected_plant,
        corrupted_accepted=f.corrupted_accepted,
        outcome=outcome,
        time_to_fault_s=f.time_to_fault_s,
        time_to_safe_state_s=f.time_to_safe_state_s if plan.stop_due else None,
        max_true_speed_mm_s=f.max_true_speed_mm_s,
        max_reverse_mm=f.max_reverse_mm,
        drove_without_arm=f.drove_without_arm,
        odometry_distance_error_percent=odometry_distance_error_percent(result, scenario),
        estimator=campaign_columns(report.estimation),
        ape_percent=mean_ape(report),
        fault=f.final_fault,
        fault_at_stop=f.fault_at_stop,
        stop_due=plan.stop_due,
        since_last_host_command_s=f.since_last_host_command_s,
        injected_by_kind=f.injected_by_kind,
        sim_time_s=report.sim_time_s,
    )


def run_campaign(plans: Sequence[FaultPlan], base: Scenario, start_s: float | None = None,
                 codec: Codec | None = None,
                 progress: Callable[[str], None] | None = None,
                 stop: Callable[[], bool] | None = None) -> list[CampaignRow]:
    """A row per plan; ``stop()`` true (SIGINT/SIGTERM) ends the run in hand with outcome
    ``interrupted`` and the campaign after its row."""
    codec = codec or load_codec()
    rows = []
    for plan in plans:
        if stop is not None and stop():
            break
        if progress is not None:
            progress(plan.name)
        if start_s is not None:
            plan = with_start(plan, start_s)
        scenario = replace(base, faults=plan)
        rows.append(row_for(plan, run_lockstep(scenario, codec=codec, stop=stop), scenario))
    return rows


def column(row: CampaignRow, name: str) -> Any:
    """The value of one of the table's ``COLUMNS`` in ``row``."""
    return getattr(row.estimator if name in CAMPAIGN_COLUMNS else row, name)


def cell(value: Any) -> str:
    """A table cell: '-' for None, floats to 3 decimals."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)


def format_campaign(rows: Sequence[CampaignRow]) -> str:
    header = HEADER
    table = [header] + [tuple(cell(column(r, c)) for c in COLUMNS) for r in rows]
    widths = [max(len(line[k]) for line in table) for k in range(len(header))]
    out = ["  ".join(cell.ljust(w) for cell, w in zip(line, widths, strict=True)).rstrip()
           for line in table]
    out.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(out)

