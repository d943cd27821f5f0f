"""Cost of one estimator step (EKF predict + update), in microseconds.

Not a timed test: run ``.venv/bin/python benchmarks/estimator_bench.py [--steps N]``.
It feeds synthetic measurements of a robot at 50 mm/s through a bend (all seven
measurements and the map's curvature each step, the largest update, every group
through the innovation gate) and prints the median, 10th and 90th percentile of the
wall time per step; then the same for the map matcher's step on its own.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from firmware_model.estimator import Measurements, SlipEstimator
from firmware_model.map_match import MapMatchConfig, MapMatcher
from hil.wiring import estimator_config_for, pipe_map_for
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
            map_curvature=(kappa, 0.01 * kappa) if k > 50 else None,
        )
        t0 = time.perf_counter_ns()
        est.step(0.02, m)
        est.estimate(k * 0.02)
        times.append((time.perf_counter_ns() - t0) / 1000.0)
    return times


def bench_matcher(steps: int, seed: int = 7) -> list[float]:
    """The map matcher's step through the paper network's turn-rate profile."""
    rng = np.random.default_rng(seed)
    network = load_network("paper")
    matcher = MapMatcher(pipe_map_for(network, PAPER_ROBOT),
                         MapMatchConfig(gyro_noise_rad_s=PAPER_ROBOT.gyro_noise_rad_s))
    times: list[float] = []
    for k in range(steps):
        d = k * 1.0 % 2800.0
        kappa = math.hypot(*network.mean_curvature(100.0 + d, 122.0))
        rate = abs(50.0 * kappa + float(rng.normal(0.0, 0.002)))
        t0 = time.perf_counter_ns()
        matcher.step(k * 0.02, d, 1.0, 50.0, 0.002, rate)
        times.append((time.perf_counter_ns() - t0) / 1000.0)
    return times


def _quantiles(times: list[float]) -> str:
    q = statistics.quantiles(times, n=10)
    return (f"median {statistics.median(times):.1f} us, p10 {q[0]:.1f} us, "
            f"p90 {q[-1]:.1f} us over {len(times)} steps")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    args = parser.parse_args()
    times = bench(args.steps)[100:]  # leave the first steps (caches, start-up) out
    print("estimator step (predict, gate and update of 7 measurements and the map's "
          f"curvature, estimate): {_quantiles(times)}")
    print(f"map matcher step: {_quantiles(bench_matcher(args.steps)[100:])}")


if __name__ == "__main__":
    main()
