"""Every run report records its parameters, the tool version and the DBC's SHA-256."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from dbc import DBC_PATH
from hil.cli import main
from sim_plant import PAPER_ROBOT

SHORT = Path(__file__).parent / "data" / "short.toml"


def test_run_report_records_params_version_and_dbc(tmp_path: Path, capsys) -> None:
    out = tmp_path / "p.json"
    code = main(["run", "--network", str(SHORT), "--param", "mass_kg=6", "--json", str(out),
                 "-q"])
    capsys.readouterr()
    assert code == 0
    report = json.loads(out.read_text())
    assert report["robot_overrides"] == {"mass_kg": 6.0}
    assert report["params"]["mass_kg"] == 6.0
    assert report["params"]["module_stiffness_n_per_mm"] == \
        PAPER_ROBOT.module_stiffness_n_per_mm
    assert report["dbc_sha256"] == hashlib.sha256(DBC_PATH.read_bytes()).hexdigest()
    assert report["tool_version"] not in ("", "unknown")
    assert all(s["max_abs_current_a"] > 0.0 for s in report["sections"])
