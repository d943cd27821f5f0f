"""The console's figures (docs/operator.md): textual's pilot drives ``inpipe operate``'s
console against a simulated robot on the paper network, on the wall clock: ARM, speed
up, drive into the elbow; the screenshot (SVG); then DISARM ``--repeat`` times from
the set speed, each timed from the key to the firmware leaving RUNNING and to the
robot's true standstill; and the live view's refresh rate.

    python scripts/operate_figures.py [--speed MM_S] [--repeat N] [--svg FILE]

Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from firmware_model import Firmware
from hil.console import OperatorConsole
from hil.operate import SPEED_STEP_MM_S, OperatorHost, open_console
from hil.scenario import Scenario
from sim_plant import Plant

ROOT = Path(__file__).resolve().parents[1]


async def _wait(check: Callable[[], bool], what: str, timeout_s: float = 30.0) -> None:
    end = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > end:
            raise TimeoutError(f"no {what} within {timeout_s:g} s")
        await asyncio.sleep(0.002)


async def run(speed: float, repeat: int, svg: Path | None) -> tuple[list[tuple[float, float]],
                                                                  float]:
    app = OperatorConsole(open_console(Scenario(network="paper", clock="wall")))
    out: list[tuple[float, float]] = []
    async with app.run_test(size=(120, 34)) as pilot:
        host, robot = app.host, app.parts.robot
        assert robot is not None
        plant, firmware = robot.setup.plant, robot.firmware
        await _wait(lambda: app.started and host.arm_token is not None and host.robot_seen,
                    "robot")
        t0, n0 = time.monotonic(), app.refreshes
        for i in range(repeat):
            await pilot.press("a", *["up"] * round(speed / SPEED_STEP_MM_S))
            await _wait(lambda: firmware.state.value == "RUNNING",
                        f"RUNNING after the ARM of round {i + 1} (fault {firmware.fault.value})")
            await asyncio.sleep(4.0 if i == 0 else 1.5)  # at speed (the ramp: 0.5 s)
            if i == 0 and svg is not None:
                app.save_screenshot(filename=svg.name, path=str(svg.parent))
            watch = threading.Thread(target=_watch, args=(host, firmware, plant, out))
            watch.start()
            await pilot.press("space")  # the pilot returns well after the key is handled
            await _wait(lambda: not watch.is_alive(), "stop")  # noqa: B023
            await _wait(lambda: firmware.state.value == "IDLE", "IDLE")
        rate = (app.refreshes - n0) / (time.monotonic() - t0)
        await pilot.press("q")
    return out, rate


def _watch(host: OperatorHost, firmware: Firmware, plant: Plant,
           out: list[tuple[float, float]]) -> None:
    """From the DISARM key (the host's stamp of it): when the firmware left RUNNING and
    when the robot's true speed fell below 0.5 mm/s (a braked robot's speed wanders
    within 0.4 mm/s: the plant's creep)."""
    while host.disarm_key_s is None or firmware.state.value == "RUNNING":
        time.sleep(0.0005)
    key = host.disarm_key_s
    left = time.monotonic() - key
    while abs(plant.state.body_speed_m_s) >= 0.5e-3:
        time.sleep(0.0005)
    out.append((left, time.monotonic() - key))
    host.disarm_key_s = None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--speed", type=float, default=50.0)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--svg", type=Path, default=None)
    args = parser.parse_args()
    times, rate = asyncio.run(run(args.speed, args.repeat, args.svg))
    print(f"live view: {rate:.1f} refreshes/s")
    left = [t[0] * 1e3 for t in times]
    stood = [t[1] * 1e3 for t in times]
    print(f"\nDISARM at {args.speed:g} mm/s, {len(times)} times (wall clock, ms from the key)")
    print("| | median | max |\n|---|---|---|")
    print(f"| firmware out of RUNNING | {statistics.median(left):.0f} | {max(left):.0f} |")
    print(f"| robot standing (true speed < 0.5 mm/s) | {statistics.median(stood):.0f} | "
          f"{max(stood):.0f} |")


if __name__ == "__main__":
    main()
