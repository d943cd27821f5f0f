"""Missions (hil.mission): the file's validation, the controller's decisions on a
scripted robot, and whole missions in lockstep and on the wall clock, their stops
judged against the simulator's truth."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from hil.mission import (
    Mission,
    MissionConfig,
    MissionController,
    RobotView,
    Step,
    inspection_mission,
    load_mission,
)
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
from inpipe.errors import ConfigError
from sim_plant import PAPER_ROBOT, load_network
from tests.helpers import ROOT, cli, one_line_error

EXAMPLE = ROOT / "docs" / "missions" / "paper-inspection.toml"


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "m.toml"
    path.write_text(text)
    return path


# -- the file ---------------------------------------------------------------------------
def test_example_mission_loads():
    mission = load_mission(EXAMPLE)
    assert [s.action for s in mission.steps] == ["goto", "wait_s", "goto", "back_out"]
    assert mission.steps[0].value == pytest.approx(2215.67)


@pytest.mark.parametrize(("text", "says"), [
    ("", "no [[step]]"),
    ("[[step]]\ngoto = 1\nwait_s = 2\n", "step 1: needs exactly one of"),
    ("[[step]]\nwait_s = 1\n[[step]]\n", "step 2: needs exactly one of"),
    ("[[step]]\ngoto = 1\n[[step]]\nspeed = 0\n", "step 2: speed must be > 0"),
    ("[[step]]\nback_out = false\n", "step 1: back_out must be true"),
    ("[[step]]\ngoto = -5\n", "step 1: goto must be >= 0"),
    ("[[step]]\ngoto = 'far'\n", "step 1: goto must be a finite number"),
    ("[[step]]\ngoto = nan\n", "step 1: goto must be a finite number"),
    ("[[step]]\ngoto = 10\nsped = 3\n", "step 1: unknown key 'sped'"),
    ("[[step]]\ngoto = 10\nfoo = 1\n", "step 1: unknown key"),
    ("steps = 3\n", "unknown key 'steps'"),
    ("[[step]\n", "invalid TOML"),
])
def test_bad_mission_is_one_line_naming_file_and_step(tmp_path, capsys, text, says):
    path = _write(tmp_path, text)
    with pytest.raises(ConfigError, match=r"m\.toml") as err:
        load_mission(path)
    assert says in str(err.value)
    out = one_line_error(capsys, ["run", "--mission", str(path)])
    assert str(path) in out and says in out


def test_mission_off_the_network_is_refused(tmp_path, capsys):
    path = _write(tmp_path, "[[step]]\ngoto = 100\n[[step]]\ngoto = 99999\n")
    out = one_line_error(capsys, ["run", "--network", "vertical", "--mission", str(path)])
    assert "step 2: goto 99999 mm is off the network" in out
    out = one_line_error(capsys, ["host", "--network", "vertical", "--interface", "virtual",
                                  "--mission", str(path)])
    assert "step 2" in out
    missing = one_line_error(capsys, ["run", "--mission", str(tmp_path / "none.toml")])
    assert "cannot read mission file" in missing


# -- the controller, on a scripted robot ------------------------------------------------
def _controller(*steps: Step, cruise: float = 50.0) -> MissionController:
    return MissionController(Mission(steps, "t"), MissionConfig(entry_mm=100.0,
                                                                cruise_mm_s=cruise))


def test_goto_arms_cruises_ramps_down_and_settles():
    ctl = _controller(Step("goto", 400.0))
    assert ctl.command(0.0, RobotView("IDLE", "NONE", 100.0, 0.0)).request == "ARM"
    cruise = ctl.command(0.02, RobotView("RUNNING", "NONE", 100.0, 0.0))
    assert (cruise.request, cruise.target_mm_s) == ("NONE", 50.0)
    targets = [ctl.command(1.0, RobotView("RUNNING", "NONE", 400.0 - d, 30.0)).target_mm_s
               for d in (20.0, 10.0, 2.0, 0.5)]
    assert targets == sorted(targets, reverse=True) and targets[0] < 50.0
    assert targets[-1] == pytest.approx(max(3.0, math.sqrt(2 * 40.0 * 0.5)))
    assert ctl.command(1.1, RobotView("RUNNING", "NONE", 399.9, 2.0)).target_mm_s == 0.0
    ctl.command(1.2, RobotView("RUNNING", "NONE", 400.0, 0.1))
    assert not ctl.outcomes  # still settling
    last = ctl.command(1.6, RobotView("RUNNING", "NONE", 400.05, 0.0, 400.4))
    assert last.request == "DISARM" and ctl.over
    (step,) = ctl.outcomes
    assert (step.status, step.position_mm, step.true_position_mm) == ("reached", 400.05, 400.4)
    assert not ctl.finished
    ctl.command(1.7, RobotView("IDLE", "NONE", 400.05, 0.0))
    assert ctl.finished and ctl.report().outcome == "completed"


def test_a_reversal_goes_through_disarm_and_a_new_arm():
    ctl = _controller(Step("goto", 300.0), Step("back_out"))
    ctl.command(0.0, RobotView("RUNNING", "NONE", 100.0, 0.0))  # driving forwards
    ctl.command(0.1, RobotView("RUNNING", "NONE", 300.0, 0.0))
    ctl.command(0.5, RobotView("RUNNING", "NONE", 300.0, 0.0))  # reached
    assert [s.status for s in ctl.outcomes] == ["reached"]
    assert ctl.command(0.6, RobotView("RUNNING", "NONE", 300.0, 0.0)).request == "DISARM"
    assert ctl.command(0.7, RobotView("STOPPING", "NONE", 300.0, 0.0)).request == "DISARM"
    assert ctl.command(0.8, RobotView("IDLE", "NONE", 300.0, 0.0)).request == "ARM"
    back = ctl.command(3.9, RobotView("RUNNING", "NONE", 300.0, 0.0))
    assert back.request == "NONE" and back.target_mm_s == -50.0


def test_speed_and_wait_steps():
    ctl = _controller(Step("speed", 20.0), Step("wait_s", 1.0), Step("goto", 500.0))
    view = RobotView("RUNNING", "NONE", 100.0, 0.0)
    assert ctl.command(0.0, view).target_mm_s == 0.0  # speed done, waiting
    assert ctl.command(0.98, view).target_mm_s == 0.0
    assert ctl.command(1.0, view).target_mm_s == 20.0  # the wait is over: the new cruise
    assert [s.status for s in ctl.outcomes] == ["done", "done"]


@pytest.mark.parametrize(("view", "why"), [
    (RobotView("FAULT", "HOST_TIMEOUT", 200.0, 0.0), "HOST_TIMEOUT"),
    (RobotView("STOPPING", "SLIDING", 200.0, 10.0), "SLIDING"),
])
def test_a_fault_aborts_and_skips_the_rest(view, why):
    ctl = _controller(Step("goto", 400.0), Step("wait_s", 1.0), Step("back_out"))
    ctl.command(0.0, RobotView("RUNNING", "NONE", 100.0, 0.0))
    assert ctl.command(1.0, view).request == "DISARM"
    assert [(s.status, s.fault) for s in ctl.outcomes] == [
        ("aborted", why), ("skipped", "NONE"), ("skipped", "NONE")]
    report = ctl.report()
    assert (report.outcome, report.aborted_by) == ("aborted", why)


def test_the_operators_disarm_aborts():
    ctl = _controller(Step("goto", 400.0))
    ctl.command(0.0, RobotView("RUNNING", "NONE", 150.0, 50.0))
    ctl.abort("DISARM", 0.5)
    assert ctl.command(0.52, RobotView("RUNNING", "NONE", 160.0, 50.0)).request == "DISARM"
    assert ctl.outcomes[0].status == "aborted" and ctl.outcomes[0].fault == "DISARM"


# -- whole missions ----------------------------------------------------------------------
def inspection(network: str) -> Mission:
    return inspection_mission(load_network(network), PAPER_ROBOT.robot_length_mm / 2.0)


@pytest.mark.slow
@pytest.mark.parametrize("odometer", [True, False], ids=["odometer", "no-odometer"])
@pytest.mark.parametrize("network", ["paper", "s-bend-horizontal", "bends-45-out-of-plane"])
def test_inspection_mission_stops_on_the_truth(network, odometer):
    """The issue's "Done when": every stop within 5 mm of its goal with the odometer
    wheel, 20 mm without, true position, no fault."""
    limit = 5.0 if odometer else 20.0
    result = run_lockstep(Scenario(network=network, odometer=odometer,
                                   mission=inspection(network)))
    report = result.report
    mission = report.mission
    assert mission is not None
    assert (report.outcome, mission.outcome, report.firmware.fault) == \
        ("completed", "completed", "NONE")
    moves = [s for s in mission.steps if s.action in ("goto", "back_out")]
    assert [s.status for s in mission.steps] == ["reached", "done", "reached", "reached"]
    for step in moves:
        assert step.goal_mm is not None and step.true_position_mm is not None
        assert abs(step.true_position_mm - step.goal_mm) <= limit, step
    # the run ends where the back-out stopped: the plant's own position, not a frame's
    entry = moves[-1].goal_mm
    assert entry is not None
    assert abs(report.final_position_mm - entry) <= limit
    wait = mission.steps[1]
    assert wait.started_s is not None and wait.ended_s is not None
    assert wait.ended_s - wait.started_s == pytest.approx(5.0, abs=0.03)


SHORT_MISSION = "[[step]]\ngoto = 250\n[[step]]\nwait_s = 0.5\n[[step]]\nback_out = true\n"


def test_lockstep_mission_is_deterministic(tmp_path):
    path = _write(tmp_path, SHORT_MISSION)
    logs, reports = [], []
    for name in ("a", "b"):
        assert cli(["run", "--network", "vertical", "--mission", str(path), "-q",
                    "--log", str(tmp_path / f"{name}.log"),
                    "--json", str(tmp_path / f"{name}.json")]) == 0
        logs.append((tmp_path / f"{name}.log").read_bytes())
        report = json.loads((tmp_path / f"{name}.json").read_text())
        reports.append(report["mission"])
    assert logs[0] == logs[1]
    assert reports[0] == reports[1]
    steps = reports[0]["steps"]
    assert [s["status"] for s in steps] == ["reached", "done", "reached"]
    assert abs(steps[0]["true_position_mm"] - 250.0) < 5.0
    assert abs(steps[2]["true_position_mm"] - 100.0) < 5.0


@pytest.mark.slow
@pytest.mark.realtime
def test_wall_clock_mission(tmp_path, quiet_background):
    """The same short mission with the three nodes on the wall clock (in a fresh
    interpreter, as the other wall-clock runs)."""
    path = _write(tmp_path, SHORT_MISSION)
    out = tmp_path / "w.json"
    subprocess.run([sys.executable, "-m", "hil.cli", "run", "--network", "vertical",
                    "--clock", "wall", "--mission", str(path), "-q", "--json", str(out)],
                   cwd=ROOT, capture_output=True, text=True, timeout=300, check=True)
    report = json.loads(out.read_text())
    assert report["outcome"] == "completed"
    steps = report["mission"]["steps"]
    assert [s["status"] for s in steps] == ["reached", "done", "reached"]
    for step in (steps[0], steps[2]):
        assert abs(step["true_position_mm"] - step["goal_mm"]) < 5.0
