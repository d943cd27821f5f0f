"""``inpipe operate``: the console driven by textual's own pilot (keys in, screen out)
against a simulated robot on the wall clock; the live view's text; the command line."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time
from collections.abc import Callable

import pytest

pytest.importorskip("textual")

from firmware_model.firmware import Fault
from hil.console import OperatorConsole
from hil.operate import (
    FAULT_MEANINGS,
    Telemetry,
    map_strip,
    open_console,
    status_text,
)
from hil.scenario import Scenario
from sim_plant import load_network
from tests.helpers import ROOT, SHORT, one_line_error

SIZE = (120, 40)


async def until(check: Callable[[], bool], timeout_s: float = 20.0) -> bool:
    """Let the console run until ``check()`` holds (False after ``timeout_s``)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if check():
            return True
        await asyncio.sleep(0.05)
    return check()


def test_every_fault_has_a_meaning():
    assert set(FAULT_MEANINGS) == {f.value for f in Fault}


def test_map_strip_marks_segments_position_and_sigma():
    net = load_network("paper")
    strip = map_strip(net, 1500.0, 100.0, width=60)
    assert len(strip) == 60 and strip.count("@") == 1
    assert strip.count("|") == len(net.segments) - 1
    assert strip.index("<") < strip.index("@") < strip.index(">")
    assert "~" in strip and "=" in strip
    assert "@" not in map_strip(net, None, None)


def test_status_text_shows_a_fault_and_its_way_out():
    t = Telemetry(state="FAULT", fault="HOST_TIMEOUT", target_mm_s=0.0, commanded_mm_s=0.0,
                  measured_mm_s=0.0, position_mm=700.0, position_std_mm=1.5, segment=1,
                  map_matched=True, slip=(0.01, -0.02, 0.0), slip_valid=(True, False, True),
                  current_a=0.4, voltage_v=24.0, frame_rates={"FW_Heartbeat": 10.0},
                  bad_frames=2, rejected_by_firmware=3, mode="armed")
    text = status_text(t, load_network("paper"))
    assert "fault HOST_TIMEOUT" in text and FAULT_MEANINGS["HOST_TIMEOUT"] in text
    assert "press c to clear" in text
    assert "segment 1 (elbow)" in text and "+- 1.5 mm" in text
    assert "B  -2.00 % (invalid)" in text
    assert "E2E/decode errors 2" in text and "firmware rejected 3" in text


def test_operate_needs_transmit_permission_on_a_real_interface(capsys):
    err = one_line_error(capsys, ["operate", "--interface", "socketcan", "--channel", "vcan0"])
    assert "--allow-transmit" in err


def _console() -> OperatorConsole:
    """The console against a simulated robot on the short horizontal network (a braked
    robot in a vertical pipe creeps down and latches SLIDING while the test waits)."""
    return OperatorConsole(open_console(Scenario(network=SHORT, clock="wall")))


def said(app: OperatorConsole, text: str) -> Callable[[], bool]:
    return lambda: any(text in line for line in app.message_lines())


async def keys_drive_stop_reverse_and_disarm() -> None:
    app = _console()
    async with app.run_test(size=SIZE) as pilot:
        host, robot = app.host, app.parts.robot
        assert robot is not None
        assert await until(lambda: app.started and host.fw_state == "IDLE"
                           and host.robot_seen and host.arm_token is not None)
        await pilot.press("up")
        await pilot.press("c")
        assert await until(said(app, "FASTER refused: not armed"))
        assert said(app, "CLEAR refused: no fault latched")()
        await pilot.press("a")
        await pilot.press("up", "up", "up", "down")
        assert await until(lambda: "state RUNNING" in app.status())
        assert await until(lambda: "firmware target  +20.00" in app.status())
        assert await until(lambda: host.position_mm is not None and
                           host.position_mm > 130.0)
        await pilot.press("a")  # armed already: refused, on screen
        assert await until(said(app, "ARM refused: the firmware is RUNNING"))
        await pilot.press("s")
        assert await until(lambda: "console   +0.00" in app.status())
        assert await until(lambda: abs(robot.setup.plant.state.body_speed_m_s) < 1e-3)
        stopped_at = robot.setup.plant.state.position_mm
        await pilot.press("r", "up")  # reverse: the firmware stops, re-arms, backs
        assert await until(lambda: "firmware target  -10.00" in app.status(), 30.0), \
            (app.status(), app.message_lines())
        assert await until(lambda: robot.setup.plant.state.position_mm <
                           stopped_at - 2.0)
        assert robot.firmware.fault is Fault.NONE
        await pilot.press("space")
        assert await until(lambda: robot.firmware.state.value in ("STOPPING", "IDLE"))
        assert await until(said(app, "DISARM acknowledged"))
        assert await until(lambda: "state IDLE" in app.status())
        # IDLE once the reference is under 0.5 mm/s: the body is braked a moment later
        assert await until(lambda: abs(robot.setup.plant.state.body_speed_m_s) < 1e-3)
        assert app.refreshes > 0
        await pilot.press("q")
    assert app.return_code == 0


async def goto_back_out_and_a_fault_cleared() -> None:
    app = _console()
    async with app.run_test(size=SIZE) as pilot:
        host, robot = app.host, app.parts.robot
        assert robot is not None
        plant = robot.setup.plant
        assert await until(lambda: app.started and host.arm_token is not None
                           and host.robot_seen)
        await pilot.press("g", *"220", "enter")
        assert await until(said(app, "goto 220 mm: reached"), 30.0)
        assert abs(plant.state.position_mm - 220.0) < 5.0  # the truth
        await pilot.press("g", *"far", "enter")
        assert await until(said(app, "not a distance in mm"))
        await pilot.press("b")
        assert await until(said(app, "back out: reached"), 30.0), app.message_lines()
        assert abs(plant.state.position_mm - robot.entry_mm) < 5.0
        # reached: the console holds the robot at speed 0 under the firmware's control
        assert robot.firmware.state.value == "RUNNING"
        assert "console   +0.00" in app.status()
        robot.firmware.latch_fault(Fault.OVERCURRENT)  # the simulated robot's fault
        assert await until(lambda: "fault OVERCURRENT" in app.status())
        assert FAULT_MEANINGS["OVERCURRENT"] in app.status()
        assert "way out: press c to clear the fault and re-arm" in app.status()
        await pilot.press("a")
        assert await until(said(app, "ARM refused: fault OVERCURRENT latched"))
        await pilot.press("c")
        assert await until(lambda: robot.firmware.state.value == "ARMED"
                           and robot.firmware.fault is Fault.NONE)
        assert await until(lambda: "state ARMED" in app.status())
        await pilot.press("space", "q")
    assert app.return_code == 0


def _pilot_in_fresh_interpreter(scenario: str) -> None:
    """Run a pilot scenario of this module in a fresh interpreter, as the other
    wall-clock runs: the console's threads (the screen's among them) take real-time
    scheduling there, which a pytest process must not."""
    code = f"import asyncio, tests.test_operate as t; asyncio.run(t.{scenario}())"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-4000:]


@pytest.mark.slow
@pytest.mark.realtime
def test_keys_drive_stop_reverse_and_disarm(quiet_background):
    _pilot_in_fresh_interpreter("keys_drive_stop_reverse_and_disarm")


@pytest.mark.slow
@pytest.mark.realtime
def test_goto_back_out_and_a_fault_cleared(quiet_background):
    _pilot_in_fresh_interpreter("goto_back_out_and_a_fault_cleared")
