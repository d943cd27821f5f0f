"""Every run report records its parameters, the tool version and the DBC's SHA-256."""

from __future__ import annotations

import dataclasses
import hashlib
import json

from dbc import DBC_PATH
from sim_plant import PAPER_ROBOT


def test_run_report_records_params_version_and_dbc(cli_short_run) -> None:
    assert cli_short_run.status == 0, cli_short_run.err
    report = json.loads((cli_short_run.folder / "r.json").read_text())
    assert report["robot_overrides"] == {}
    assert report["params"] == json.loads(json.dumps(dataclasses.asdict(PAPER_ROBOT)))
    assert report["dbc_sha256"] == hashlib.sha256(DBC_PATH.read_bytes()).hexdigest()
    assert report["tool_version"] not in ("", "unknown")
    assert all(s["max_abs_current_a"] > 0.0 for s in report["sections"])


def test_param_option_is_recorded(cli_fault_run) -> None:
    """``--param mass_kg=6``: the changed parameter and the whole set in the report."""
    report = json.loads((cli_fault_run.folder / "r.json").read_text())
    assert report["robot_overrides"] == {"mass_kg": 6.0}
    assert report["params"]["mass_kg"] == 6.0
    assert report["params"]["module_stiffness_n_per_mm"] == \
        PAPER_ROBOT.module_stiffness_n_per_mm
    assert report["dbc_sha256"] == hashlib.sha256(DBC_PATH.read_bytes()).hexdigest()
