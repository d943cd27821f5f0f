"""summary.md and plots from rows (made up here: no run), for each kind of study."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from hil.sweep.execute import SweepRun
from hil.sweep.sampling import sample_matrix, study_cases
from hil.sweep.study import Study, study_from_mapping
from hil.sweep.summary import write_summary
from hil.sweep.theory import climb_preload_limit_mm, climb_preload_slide_mm
from sim_plant import PAPER_ROBOT


def _summarise(study: Study, rows: list[dict[str, Any]], out: Path) -> str:
    cases = study_cases(study)
    run = SweepRun(cases, len(cases), 0, 0, 1.0, 2)
    return write_summary(study, run, pd.DataFrame(rows), out).read_text()


def test_seed_axis_gives_distributions(tmp_path: Path) -> None:
    study = study_from_mapping({"name": "mc", "metrics": ["x", "outcome"],
                                "axes": {"seed": {"start": 1, "stop": 20, "step": 1},
                                         "differential": ["three_output", "locked"]}},
                               "test", tmp_path)
    rows = [{"case_key": c.key, "status": "ok", "x": float(c.inputs["seed"] or 0),
             "outcome": "completed", **c.inputs} for c in study_cases(study)]
    text = _summarise(study, rows, tmp_path)
    assert "| differential=three_output | 20 | 10.5 |" in text  # n, mean of seeds 1-20
    assert "completed: 20" in text
    assert (tmp_path / "hist-x.png").stat().st_size > 0


def test_morris_gives_indices_and_a_bar_chart(tmp_path: Path) -> None:
    study = study_from_mapping({
        "name": "sens", "metrics": ["y"],
        "axes": {"param.mass_kg": {"start": 4, "stop": 6},
                 "param.wall_friction": {"start": 0.3, "stop": 0.6}},
        "sampling": {"method": "morris", "n": 6}}, "test", tmp_path)
    cases = study_cases(study)
    matrix = sample_matrix(study)
    rows = [{"case_key": c.key, "status": "ok", "y": 10.0 * x[0] + 0.1 * x[1]}
            for c, x in zip(cases, matrix, strict=True)]
    text = _summarise(study, rows, tmp_path)
    table = text[text.index("| input |"):]
    mass = next(line for line in table.splitlines() if "param.mass_kg" in line)
    friction = next(line for line in table.splitlines() if "param.wall_friction" in line)
    assert float(mass.split("|")[2]) > 100 * float(friction.split("|")[2])  # mu_star
    assert (tmp_path / "sensitivity.png").stat().st_size > 0


def test_climb_envelope_summary_checks_the_boundary(tmp_path: Path) -> None:
    study = study_from_mapping({
        "name": "climb", "metrics": ["derived.motion"],
        "base": {"network": "vertical"},
        "axes": {"param.spring_preload_mm": {"start": 0.4, "stop": 2.0, "num": 17},
                 "param.wall_friction": [0.2, 0.5]}}, "test", tmp_path)

    def motion(preload: float, mu: float) -> str:
        if preload < climb_preload_slide_mm(PAPER_ROBOT, mu):
            return "slid_back"
        return "stalled" if preload < climb_preload_limit_mm(PAPER_ROBOT, mu) else "completed"

    rows = [{"case_key": c.key, "status": "ok", "derived.max_abs_slip": 0.01,
             "derived.motion": motion(float(c.inputs["param.spring_preload_mm"] or 0),
                                      float(c.inputs["param.wall_friction"] or 0)),
             **c.inputs} for c in study_cases(study)]
    text = _summarise(study, rows, tmp_path)
    assert "| 0.2 | 0.4-1.5 | 1.572 | 1.6-1.7 | 1.746 | 1.8-2 | yes |" in text
    rows[0]["derived.motion"] = "completed"  # preload 0.4 at mu 0.2: against the theory
    text = _summarise(study, rows, tmp_path)
    assert "| 0.2 | 0.5-1.5 |" in text and "| no |" in text
    assert (tmp_path / "heatmap-derived-motion.png").stat().st_size > 0
