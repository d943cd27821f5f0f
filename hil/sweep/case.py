"""One case on a worker: a full lockstep ``inpipe run`` and its row.

A row holds the case's inputs, its key, the tool version, the DBC's SHA-256 and every
figure of the run's report flattened with dots (``sections.elbow.ape_percent``,
``estimation.distance_error_percent``, ``params.mass_kg``), plus a few figures derived
from the report under ``derived.``. A case that raises is a row too: ``status`` is
``failed`` and ``error`` says why.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from dbc import load_codec
from hil.analysis.provenance import file_sha256, tool_version
from hil.analysis.reports import SCHEMA_VERSION
from hil.sweep.study import PARAM_PREFIX, RUN_DEFAULTS, Value

#: Report entries that are not figures of the run: the wall clock.
WALL_CLOCK = ("wall_time_s", "real_time_factor")


def flatten(data: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts and lists as one level, names joined with dots; a report's sections
    are named by their section name (``sections.elbow.ape_percent``)."""
    out: dict[str, Any] = {}
    if isinstance(data, Mapping):
        items: list[tuple[str, Any]] = [(str(k), v) for k, v in data.items()]
    elif isinstance(data, list | tuple):
        named = all(isinstance(v, Mapping) and "name" in v for v in data) and data
        items = [(str(v["name"]) if named else str(i), v) for i, v in enumerate(data)]
    else:
        return {prefix: data}
    for key, value in items:
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, Mapping | list | tuple) and value:
            out.update(flatten(value, name))
        elif isinstance(value, Mapping | list | tuple):
            continue  # an empty table holds no figure
        else:
            out[name] = value
    return out


#: The derived figures that are a largest value of one signal, and that signal (message,
#: signal): the DBC's range bounds what the frames can carry (dbc.codec saturates).
SIGNAL_OF: dict[str, tuple[str, str]] = {
    "derived.max_abs_slip": ("SIM_TruthSlip", "SlipA"),
    "derived.bend_max_abs_slip": ("SIM_TruthSlip", "SlipA"),
    "derived.max_abs_current_a": ("PLANT_MotorEncoder", "MotorCurrent"),
}
#: Suffix of the flag beside each of them: the figure is at its signal's range limit (to
#: half a step), so the true value may be larger (docs/sweep.md).
AT_DBC_LIMIT = "_at_dbc_limit"


#: The ``derived.*`` figures: JSON type and meaning (hil/schemas/sweep-row.schema.json).
DERIVED_TYPES: dict[str, tuple[str | list[str], str]] = {
    "derived.motion": ("string", "completed; slid_back: ended below its start; stalled: "
                                 "neither arrived nor went below its start in time"),
    "derived.max_abs_slip": (["number", "null"], "largest true |slip| over the sections"),
    "derived.max_abs_current_a": (["number", "null"], "largest |motor current| over the "
                                                      "sections [A]"),
    "derived.bend_ape_percent": (["number", "null"], "mean APE of the steady bends [%]"),
    "derived.bend_ape_max_percent": (["number", "null"], "largest APE of a steady bend [%]"),
    "derived.bend_max_abs_slip": (["number", "null"], "largest true |slip| in a steady bend"),
    "derived.slip_rmse_max": (["number", "null"], "the worst track's slip RMSE"),
    "derived.abs_distance_error_percent": (["number", "null"], "|estimator distance error| "
                                                               "[%]"),
    **{name + AT_DBC_LIMIT: (["boolean", "null"], f"{name} is at its signal's DBC range: "
                                                  "the true value may be larger")
       for name in SIGNAL_OF},
    "derived.fault_outcome": ("string", "a faulted case: the campaign's outcome"),
}


def derived_figure_types() -> dict[str, tuple[str | list[str], str]]:
    return dict(DERIVED_TYPES)


def row_head_types() -> dict[str, tuple[str | list[str], str]]:
    """The JSON types and meanings of the columns every row has (:func:`case_row_head`,
    and the study's name and the status the runner adds)."""
    kinds = {bool: "boolean", int: "integer", float: "number", str: "string"}
    inputs: dict[str, tuple[str | list[str], str]] = {
        name: (["string", "null"] if default is None else kinds[type(default)],
               f"input of the case (inpipe run's default: {default!r})")
        for name, default in RUN_DEFAULTS.items()}
    inputs["orientation"] = ("number", inputs["orientation"][1])
    return {"case_key": ("string", "hash of the case's inputs (hil.sweep.sampling)"),
            "study": ("string", "the study's name"),
            "status": ("string", "ok, or failed (error says why)"),
            "error": (["string", "null"], "why the case failed"), **inputs,
            "tool_version": ("string", "the inpipe version"),
            "dbc_sha256": ("string", "SHA-256 of the DBC"),
            "schema_version": ("integer", "version of the row's layout")}


def at_dbc_limit(figures: Mapping[str, Any]) -> dict[str, bool | None]:
    """``<figure>_at_dbc_limit`` for each figure of :data:`SIGNAL_OF`: True when its
    magnitude reaches the smaller magnitude of its signal's DBC range (less half a scale
    step), None when the figure is None."""
    db = load_codec().db
    out: dict[str, bool | None] = {}
    for name, (message, signal) in SIGNAL_OF.items():
        sig = db.get_message_by_name(message).get_signal_by_name(signal)
        bounds = [abs(b) for b in (sig.minimum, sig.maximum) if b is not None]
        value = figures.get(name)
        out[name + AT_DBC_LIMIT] = None if value is None or not bounds else \
            abs(float(value)) >= min(bounds) - sig.scale / 2
    return out


def derived_figures(report: Mapping[str, Any]) -> dict[str, Any]:
    """Study figures computed from the report alone (``derived.*``)."""
    sections = report.get("sections", [])
    bends = [s for s in sections if s["kind"] == "bend" and s["steady"]]

    def largest(rows: list[Mapping[str, Any]], key: str) -> float | None:
        values = [v for s in rows for v in (s[key].values() if isinstance(s[key], Mapping)
                                             else [s[key]])]
        values = [float(v) for v in values if v is not None and math.isfinite(float(v))]
        return max(values) if values else None

    est = report.get("estimation", {})
    moved = est.get("true_distance_mm")
    if report["outcome"] == "completed":
        motion = "completed"
    elif moved is not None and moved < -1.0:
        motion = "slid_back"  # below where it started
    else:
        motion = "stalled"  # never reached the end, nor went below its start
    out = {
        "derived.motion": motion,
        "derived.max_abs_slip": largest(sections, "max_abs_slip"),
        "derived.max_abs_current_a": largest(sections, "max_abs_current_a"),
        "derived.bend_ape_percent": (round(sum(s["ape_percent"] for s in bends) / len(bends),
                                           4) if bends else None),
        "derived.bend_ape_max_percent": largest(bends, "ape_max_percent"),
        "derived.bend_max_abs_slip": largest(bends, "max_abs_slip"),
        "derived.slip_rmse_max": largest([est], "slip_rmse") if est.get("slip_rmse") else None,
        "derived.abs_distance_error_percent": (abs(est["distance_error_percent"])
                                               if est.get("distance_error_percent") is not None
                                               else None),
    }
    out.update(at_dbc_limit(out))
    return out


def case_row_head(key: str, inputs: Mapping[str, Value]) -> dict[str, Any]:
    """The columns every row has, finished or failed: key, inputs (defaults filled),
    tool version and the DBC's SHA-256."""
    from dbc import DBC_PATH

    head: dict[str, Any] = {"case_key": key}
    head.update({name: inputs.get(name, default) for name, default in RUN_DEFAULTS.items()})
    head.update({k: v for k, v in inputs.items() if k.startswith(PARAM_PREFIX)})
    head["tool_version"] = tool_version()
    head["dbc_sha256"] = file_sha256(DBC_PATH)
    head["schema_version"] = SCHEMA_VERSION
    return head


def run_case(key: str, inputs: dict[str, Value]) -> dict[str, Any]:
    """Run one case (on a Dask worker) and return its row; never raises for the run."""
    row = case_row_head(key, inputs)
    try:
        report, extra = _run(inputs)
    except Exception as err:  # a failed case is a row with its error, not a failed study
        text = str(err).splitlines()[0] if str(err) else ""
        row.update(status="failed", error=f"{type(err).__name__}: {text}".rstrip(": "))
        return row
    row.update(status="ok", error=None)
    flat = flatten({k: v for k, v in report.items()})
    for name, value in flat.items():
        row.setdefault(name, value)
    row.update(derived_figures(report))
    row.update(extra)
    return row


def _run(inputs: Mapping[str, Value]) -> tuple[dict[str, Any], dict[str, Any]]:
    from hil.faults.campaign import row_for
    from hil.faults.plan import load_plan
    from hil.runners.lockstep import run_lockstep
    from hil.scenario import Scenario
    from sim_plant import PAPER_ROBOT

    get = {**RUN_DEFAULTS, **inputs}
    codec = load_codec()
    overrides = {k[len(PARAM_PREFIX):]: repr(v) for k, v in inputs.items()
                 if k.startswith(PARAM_PREFIX)}
    params = PAPER_ROBOT.with_overrides(overrides) if overrides else PAPER_ROBOT
    plan = load_plan(str(get["faults"]), codec) if get["faults"] is not None else None
    scenario = Scenario(network=str(get["network"]), orientation_deg=float(get["orientation"]
                                                                            or 0.0),
                        differential=str(get["differential"]), seed=int(get["seed"] or 0),
                        params=params, odometer=not get["no_odometer"], faults=plan)
    result = run_lockstep(scenario, codec=codec)
    extra: dict[str, Any] = {}
    if plan is not None:
        extra["derived.fault_outcome"] = row_for(plan, result, scenario).outcome
    return result.report.to_json(), extra
