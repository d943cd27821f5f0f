"""Study files, axes, sampling, case keys and row flattening (no run)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from hil.cli import main
from hil.faults.plan import BUILTIN_PLANS
from hil.sweep.builtin import BUILTIN_STUDIES
from hil.sweep.case import derived_figures, flatten
from hil.sweep.sampling import case_key, study_cases
from hil.sweep.study import load_study, with_cli
from inpipe.errors import ConfigError

SHORT = Path(__file__).parent / "data" / "short.toml"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "study.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_toml_study_grid(tmp_path: Path) -> None:
    path = _write(tmp_path, f"""
name = "preload-vs-friction"
[base]
network = "{SHORT}"
differential = "three_output"
seed = 1
[axes]
"param.spring_preload_mm" = {{ start = 0.4, stop = 2.0, num = 9 }}
"param.wall_friction" = [0.2, 0.3, 0.4, 0.5, 0.6]
""")
    study = load_study(str(path))
    assert study.name == "preload-vs-friction"
    axis = study.axis("param.spring_preload_mm")
    assert axis is not None and axis.values[:2] == pytest.approx((0.4, 0.6))
    cases = study_cases(study)
    assert len(cases) == 45
    assert len({c.key for c in cases}) == 45
    assert cases[0].inputs == {"network": str(SHORT.resolve()), "differential": "three_output",
                               "seed": 1, "param.spring_preload_mm": 0.4,
                               "param.wall_friction": 0.2}


def test_relative_network_is_taken_from_the_study_folder(tmp_path: Path) -> None:
    (tmp_path / "net.toml").write_text(SHORT.read_text())
    path = _write(tmp_path, 'name = "x"\n[base]\nnetwork = "net.toml"\n')
    assert load_study(str(path)).base["network"] == str((tmp_path / "net.toml").resolve())


@pytest.mark.parametrize(("text", "message"), [
    ('[base]\nseed = 1', "needs a name"),
    ('name = "x"\n[base]\nmass = 5', "unknown input 'mass'"),
    ('name = "x"\n[axes]\n"param.mass" = [1, 2]', "unknown parameter 'mass'"),
    ('name = "x"\n[base]\njson = "r.json"', "not a case input"),
    ('name = "x"\n[axes]\norientation = {start = 0, stop = 10}', "exactly one of num and step"),
    ('name = "x"\n[axes]\nseed = [1, -2]', "not a seed"),
    ('name = "x"\n[axes]\ndifferential = ["open"]', "not a differential"),
    ('name = "x"\n[base]\nnetwork = "nowhere.toml"', "no file"),
    ('name = "x"\n[base]\nfaults = "nowhere"', "fault plan"),
    ('name = "x"\n[sampling]\nmethod = "lhs"', "not one of grid"),
    ('name = "x"\n[sampling]\nmethod = "morris"\nn = 3\n[axes]\n"param.mass_kg" = [4, 6]',
     "takes bounds"),
    ('name = "x"\n[sampling]\nmethod = "sobol"\nn = 8', "needs at least one axis"),
    ('name = "x"\n[sampling]\nmethod = "random"\n[axes]\nseed = {start = 1, stop = 2}',
     "needs n"),
    ('name = "x"\n[axes]\n"param.mass_kg" = [5, -1]', "mass_kg: -1 is outside its physical range"),
    ('name = "x"\ncolour = 1', "unknown key 'colour'"),
    ('name = "x"\n[axes\n', "not valid TOML"),
])
def test_bad_study_is_one_line_error(tmp_path: Path, capsys, text: str, message: str) -> None:
    path = _write(tmp_path, text)
    assert main(["sweep", str(path), "--out", str(tmp_path / "out"), "-q"]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert message in err and str(path) in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["--axis", "orientation"], "expected NAME=VALUES"),
    (["--axis", "orientation=0:10:x"], "NUM must be an integer"),
    (["--set", "param.mass_kg=heavy"], "not a number"),
    (["--set", "log=run.log"], "not a case input"),
    (["--samples", "4"], "the study is a grid"),
])
def test_bad_cli_option_is_one_line_error(tmp_path: Path, capsys, argv: list[str],
                                          message: str) -> None:
    assert main(["sweep", "orientation", "--out", str(tmp_path / "o"), "-q", *argv]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and message in err, err


def test_unknown_study_names_the_built_ins(capsys) -> None:
    assert main(["sweep", "no-such-study"]) == 1
    err = capsys.readouterr().err
    assert "climb-envelope" in err and len(err.strip().splitlines()) == 1


def test_builtin_studies_expand() -> None:
    sizes = {name: len(study_cases(make())) for name, make in BUILTIN_STUDIES.items()}
    assert sizes["orientation"] == 25 * 3
    assert sizes["climb-envelope"] == 17 * 5
    assert sizes["estimation-monte-carlo"] == 2 * 100
    assert sizes["fault-seeds"] == len(BUILTIN_PLANS) * 50
    assert sizes["sensitivity"] == 10 * (8 + 1)  # Morris: trajectories x (inputs + 1)
    sens = study_cases(BUILTIN_STUDIES["sensitivity"]())
    assert all(isinstance(c.inputs["param.sprocket_encoder_cpr"], int) for c in sens)


def test_cli_axis_and_set_change_the_study() -> None:
    study = with_cli(load_study("orientation"), ["orientation=0:60:3"],
                     ["differential=cascade", "param.mass_kg=6"])
    cases = study_cases(study)
    assert [c.inputs["orientation"] for c in cases] == [0.0, 30.0, 60.0]
    assert {c.inputs["differential"] for c in cases} == {"cascade"}
    assert all(c.inputs["param.mass_kg"] == 6.0 for c in cases)


def test_samples_option_sets_the_samplers_n() -> None:
    study = with_cli(load_study("sensitivity"), [], [], samples=2)
    assert len(study_cases(study)) == 2 * (8 + 1)


def test_sampled_studies_are_seeded(tmp_path: Path) -> None:
    text = ('name = "s"\n[axes]\n"param.mass_kg" = {start = 4, stop = 6}\n'
            '"param.wall_friction" = {start = 0.3, stop = 0.6}\n[sampling]\n')
    for method, n, count in (("random", 5, 5), ("sobol", 4, 4 * 4), ("morris", 3, 3 * 3)):
        study = load_study(str(_write(tmp_path, text + f'method = "{method}"\nn = {n}\n')))
        first, again = study_cases(study), study_cases(study)
        assert len(first) == count
        assert [c.inputs for c in first] == [c.inputs for c in again]
        assert all(4.0 <= float(c.inputs["param.mass_kg"] or 0) <= 6.0 for c in first)


def test_case_key_hashes_canonical_inputs() -> None:
    assert case_key({}) == case_key({"seed": 1, "network": "paper", "param.mass_kg": 5.0})
    assert case_key({"seed": 2}) != case_key({"seed": 1})
    assert case_key({"param.mass_kg": 6.0}) != case_key({})
    assert len(case_key({})) == 16


def test_flatten_names_sections_and_joins_with_dots() -> None:
    report = {"outcome": "completed", "estimation": {"slip_rmse": {"A": 0.1}},
              "sections": [{"name": "elbow", "ape_percent": 0.02, "window_s": [1.0, 2.0]}],
              "robot_overrides": {}}
    assert flatten(report) == {"outcome": "completed", "estimation.slip_rmse.A": 0.1,
                               "sections.elbow.name": "elbow",
                               "sections.elbow.ape_percent": 0.02,
                               "sections.elbow.window_s.0": 1.0,
                               "sections.elbow.window_s.1": 2.0}


def test_derived_motion() -> None:
    base = {"sections": [], "estimation": {"true_distance_mm": -100.0}}
    assert derived_figures({**base, "outcome": "completed"})["derived.motion"] == "completed"
    assert derived_figures({**base, "outcome": "timeout"})["derived.motion"] == "slid_back"
    stalled = {"sections": [], "estimation": {"true_distance_mm": 20.0}, "outcome": "timeout"}
    assert derived_figures(stalled)["derived.motion"] == "stalled"


def test_a_largest_value_at_its_signals_dbc_range_is_flagged() -> None:
    """``max_abs_slip`` of a spinning track tops out at SIM_TruthSlip's range (3.2767):
    flagged, as is a current at +-30 A; values inside the range are not."""
    def section(slip: float, current: float) -> dict[str, Any]:
        return {"kind": "straight", "steady": True, "max_abs_current_a": current,
                "max_abs_slip": {"A": slip, "B": 0.1, "C": 0.1}}

    base = {"estimation": {}, "outcome": "completed"}
    at = derived_figures({**base, "sections": [section(0.2, 1.0), section(3.2767, 30.0)]})
    assert at["derived.max_abs_slip"] == 3.2767
    assert at["derived.max_abs_slip_at_dbc_limit"] is True
    assert at["derived.max_abs_current_a_at_dbc_limit"] is True
    inside = derived_figures({**base, "sections": [section(3.2765, 29.99)]})
    assert inside["derived.max_abs_slip_at_dbc_limit"] is False
    assert inside["derived.max_abs_current_a_at_dbc_limit"] is False
    assert inside["derived.bend_max_abs_slip_at_dbc_limit"] is None  # no bend


def test_config_error_type() -> None:
    with pytest.raises(ConfigError):
        load_study("not-a-study")
