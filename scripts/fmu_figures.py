"""Print the FMU's figures for docs/fmu.md: its size, and the simulation speed of the
paper's traverse (real-time factor, wall time including the FMU's instantiation) through
FMPy's ``simulate_fmu`` (every output recorded each 20 ms step), through the PI loop of
``scripts/fmu_speed_loop.py`` (FMPy's FMU2Slave, 9 outputs read a step) and, for
reference, of the same plant stepped in this process (sense and truth each step).

    python scripts/fmu_figures.py [--repeats 3]

Each figure is the median of the repeats; the machine's load makes them vary.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import fmpy
import numpy as np
from fmu_speed_loop import speed_loop

from hil.fmu.export import PlantSetup, export_fmu
from hil.plant_setup import build_plant
from sim_plant import PAPER_ROBOT, DriveInput, load_network

PERIOD_S = 0.02  # the DBC's control period; the FMU's default step size


def no_load_duty() -> float:
    """The duty that turns the unloaded motor at the paper's 120 rpm input speed."""
    p = PAPER_ROBOT
    volts = p.input_speed_rpm * 2 * math.pi / 60 * p.worm_ratio \
        * p.motor_torque_constant_nm_per_a
    return volts / p.supply_voltage_v


def timed(run: Callable[[], float], repeats: int) -> tuple[float, float]:
    """(simulated seconds, median wall seconds) of ``run``, which returns the former."""
    walls, simulated = [], 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        simulated = run()
        walls.append(time.perf_counter() - start)
    return simulated, statistics.median(walls)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    duty = no_load_duty()
    with tempfile.TemporaryDirectory() as tmp:
        fmu = export_fmu(PlantSetup("paper", PAPER_ROBOT, 0.0, "three_output", 1, PERIOD_S),
                         Path(tmp) / "paper.fmu")
        size = fmu.stat().st_size
        signal = np.array([(0.0, duty, False), (1.0, duty, False)],
                          dtype=[("time", np.float64), ("duty", np.float64),
                                 ("brake", np.bool_)])

        def simulate() -> float:
            result = fmpy.simulate_fmu(str(fmu), stop_time=600.0, output_interval=PERIOD_S,
                                       input=signal)
            return float(result["time"][-1])

        def loop() -> float:
            return float(speed_loop(fmu)["time"][-1])

        figures = [("FMPy simulate_fmu, constant duty, every output", *timed(simulate,
                                                                             args.repeats)),
                   ("FMPy FMU2Slave, PI speed loop (scripts/fmu_speed_loop.py)",
                    *timed(loop, args.repeats))]

    def in_process() -> float:
        plant = build_plant(load_network("paper"), PAPER_ROBOT, 0.0, "three_output", 1)
        drive = DriveInput(brake=False, duty=duty)
        while not plant.finished:
            plant.step(PERIOD_S, drive)
            plant.sense()
            plant.truth()
        return plant.time_s

    figures.append(("in process: Plant.step, sense, truth", *timed(in_process,
                                                                   args.repeats)))
    print(f"FMU of the paper's network: {size} bytes ({size / 1024:.0f} KiB)")
    print(f"median of {args.repeats}, Python {sys.version.split()[0]}\n")
    print("| how | simulated [s] | wall [s] | real-time factor | per 20 ms step [us] |")
    print("| --- | --- | --- | --- | --- |")
    for label, simulated, wall in figures:
        print(f"| {label} | {simulated:.2f} | {wall:.3f} | {simulated / wall:.0f} | "
              f"{wall / (simulated / PERIOD_S) * 1e6:.0f} |")


if __name__ == "__main__":
    main()
