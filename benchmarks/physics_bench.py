"""Cost of the plant alone: ``Plant.step`` + ``sense`` + ``truth`` per 20 ms period, no CAN.

Not a timed test: run ``.venv/bin/python benchmarks/physics_bench.py [--quick]``, or call
:func:`run` (the ``make bench`` aggregator does). The plant is built as a lockstep run
builds it (the paper network, the default robot with the network's overrides, seed 1,
three-output differential, orientation 0) and driven over the whole traverse at the duty
the firmware commands in the paper run's straights, with a sensor reading and a truth
sample every period, as the plant node takes them. Each repeat times one traverse; the
figure is the median over the repeats of the wall time per period, with the kernel the
plant runs (the compiled one where it is built), and, alternating with it, with the
Python kernel (``physics_python_us_per_period``). docs/physics-speed.md has the figures.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sim_plant import PAPER_ROBOT, DriveInput, Plant, load_network
from sim_plant import drivetrain as drivetrain_module
from sim_plant import kernel as python_kernel

#: The control period (the DBC's cycle time of the motor command).
PERIOD_S = 0.02
#: The duty the firmware commands at the paper's 50.265 mm/s (its median over a paper
#: run, seed 1, is 55.0 %; its 10th-90th percentiles 53.7-56.7 %).
TYPICAL_DUTY = 0.55
#: Safety limit on periods per traverse (the paper traverse takes about 2,900).
MAX_PERIODS = 10_000


def build_plant(differential: str = "three_output", orientation_deg: float = 0.0,
                seed: int = 1) -> Plant:
    """The paper scenario's plant, as a lockstep run sets it up."""
    network = load_network("paper")
    params = PAPER_ROBOT.with_overrides(
        {k: repr(v) for k, v in network.robot_overrides.items()})  # none for "paper"
    return Plant(params, network, orientation_deg % 360.0, differential,
                 np.random.default_rng(seed))


def traverse(plant: Plant, duty: float, max_periods: int = MAX_PERIODS) -> tuple[int, float]:
    """Drive ``plant`` to the network's end (or ``max_periods``): (periods, wall seconds)."""
    drive = DriveInput(brake=False, duty=duty)
    periods = 0
    t0 = time.perf_counter()
    while not plant.finished and periods < max_periods:
        plant.step(PERIOD_S, drive)
        plant.sense()
        plant.truth()
        periods += 1
    return periods, time.perf_counter() - t0


def run(quick: bool = False) -> dict[str, float | str]:
    """The figures: ``physics_us_per_period`` (median over repeats), ``physics_rtf``
    (simulated over wall time at that figure), the spread, the plant's set-up time, the
    kernel's name and the Python kernel's figure. ``quick``: two repeats of the first 500
    periods instead of five whole traverses."""
    repeats = 2 if quick else 5
    max_periods = 500 if quick else MAX_PERIODS
    kernel = drivetrain_module.kernel()
    per_period_us: dict[str, list[float]] = {"run": [], "python": []}
    build_ms: list[float] = []
    periods = 0
    try:
        for _ in range(repeats):
            for name, module in (("run", kernel), ("python", python_kernel)):
                drivetrain_module.KERNEL = module
                t0 = time.perf_counter()
                plant = build_plant()
                if name == "run":
                    build_ms.append((time.perf_counter() - t0) * 1000.0)
                periods, wall = traverse(plant, TYPICAL_DUTY, max_periods)
                per_period_us[name].append(wall / periods * 1e6)
    finally:
        drivetrain_module.KERNEL = kernel
    median = statistics.median(per_period_us["run"])
    return {
        "physics_us_per_period": median,
        "physics_rtf": PERIOD_S * 1e6 / median,
        "physics_us_per_period_min": min(per_period_us["run"]),
        "physics_us_per_period_max": max(per_period_us["run"]),
        "physics_periods": float(periods),
        "physics_repeats": float(repeats),
        "plant_build_ms": statistics.median(build_ms),
        "physics_kernel": kernel.__name__,
        "physics_python_us_per_period": statistics.median(per_period_us["python"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true",
                        help="two repeats of 500 periods instead of five traverses")
    args = parser.parse_args()
    figures = run(quick=args.quick)
    print(f"plant alone (step + sense + truth), paper network, duty {TYPICAL_DUTY:g}: "
          f"median {figures['physics_us_per_period']:.1f} us per {PERIOD_S * 1000:g} ms "
          f"period (min {figures['physics_us_per_period_min']:.1f}, max "
          f"{figures['physics_us_per_period_max']:.1f}; "
          f"{figures['physics_repeats']:.0f} repeats of {figures['physics_periods']:.0f} "
          f"periods), real-time factor {figures['physics_rtf']:.1f}, kernel "
          f"{figures['physics_kernel']}; the Python kernel "
          f"{figures['physics_python_us_per_period']:.1f} us; plant set-up "
          f"{figures['plant_build_ms']:.1f} ms")


if __name__ == "__main__":
    main()
