"""Cost of one estimator step (EKF predict + update), in microseconds.

Not a timed test: run ``.venv/bin/python benchmarks/estimator_bench.py [--steps N]``.
It feeds synthetic measurements of a robot at 50 mm/s through a bend (all seven
measurements each step, the largest update) and prints the median, 10th and 90th
percentile of the wall time per step.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from firmware_model.estimator import Measurements, SlipEstimator
from hil.estimation import estimator_config_for
from sim_plant import PAPER_ROBOT
from sim_plant.network import load_network


def bench(steps: int, seed: int = 7) -> list[float]:
    rng = np.random.default_rng(seed)
    cfg = estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output")
    est = SlipEstimator(cfg)
    kappa = 1.0 / 418.79
    times: list[float] = []
    for k in range(steps):
        v = min(50.0, 2.0 * k)
        ratios = [1.0 - cfg.pipe_inner_radius_mm * kappa * math.cos(math.radians(a))
                  for a in (0.0, 120.0, 240.0)]
        noise = rng.normal(0.0, 0.3, 5)
        m = Measurements(
            track_speed_mm_s=(v * ratios[0] + noise[0], v * ratios[1] + noise[1],
                              v * ratios[2] + noise[2]),
            shaft_speed_mm_s=v + noise[3] / 2.0,
            gyro_yz_rad_s=(float(rng.normal(0.0, 0.002)), v * kappa),
            odometer_speed_mm_s=v * (1.0 - cfg.pipe_inner_radius_mm * kappa * 0.5) + noise[4],
        )
        t0 = time.perf_counter_ns()
        est.step(0.02, m)
        est.estimate(k * 0.02)
        times.append((time.perf_counter_ns() - t0) / 1000.0)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    args = parser.parse_args()
    times = bench(args.steps)[100:]  # leave the first steps (caches, start-up) out
    q = statistics.quantiles(times, n=10)
    print(f"estimator step (predict + update of 7 measurements + estimate): median "
          f"{statistics.median(times):.1f} us, p10 {q[0]:.1f} us, p90 {q[-1]:.1f} us "
          f"over {len(times)} steps")


if __name__ == "__main__":
    main()
