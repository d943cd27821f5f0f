"""Print the README's slip-estimation table (markdown) from fresh lockstep runs.

    python scripts/estimation_table.py [--seeds 1 2 3] > /tmp/estimation.md

Every scenario of issue 3 (the paper at mu 0, 30, 60; the oil patch and the weak preload,
with and without the odometer wheel; the cascade and locked drives), each on the
virtual bus; one row per scenario and seed, with the figures of the run report's
``estimation`` section. Runs two at a time (the machines have 2 cores).
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.lockstep import Scenario, run_lockstep

NETWORKS = Path(__file__).resolve().parents[1] / "sim_plant" / "networks"


@dataclass(frozen=True)
class Case:
    label: str
    network: str = "paper"
    orientation_deg: float = 0.0
    differential: str = "three_output"
    odometer: bool = True


CASES = (
    Case("paper, mu 0"),
    Case("paper, `--orientation 30`", orientation_deg=30.0),
    Case("paper, `--orientation 60`", orientation_deg=60.0),
    Case("`--network networks/paper-oil-patch.toml`", "paper-oil-patch"),
    Case("oil patch, `--no-odometer`", "paper-oil-patch", odometer=False),
    Case("`--network networks/paper-weak-preload.toml`", "paper-weak-preload"),
    Case("weak preload, `--no-odometer`", "paper-weak-preload", odometer=False),
    Case("paper, `--differential cascade`", differential="cascade"),
    Case("paper, `--differential locked`", differential="locked"),
    Case("paper, `--no-odometer`", odometer=False),
)


def _run(case: Case, seed: int) -> dict[str, Any]:
    network: str | Path = case.network if case.network == "paper" else \
        NETWORKS / f"{case.network}.toml"
    scenario = Scenario(network=network, orientation_deg=case.orientation_deg,
                        differential=case.differential, seed=seed, odometer=case.odometer)
    est: dict[str, Any] = run_lockstep(scenario).report["estimation"]
    return est


def _tracks(values: dict[str, float | None], scale: float = 100.0) -> str:
    return " / ".join("-" if v is None else f"{v * scale:.2f}" for v in values.values())


def _max_slip(est: dict[str, Any]) -> str:
    slips = est["max_true_abs_slip"]
    if max(slips.values()) - min(slips.values()) < 0.01:
        return f"{max(slips.values()):.3f} (all)"
    worst = max(slips, key=slips.get)
    return f"{worst} {slips[worst]:.3f}"


def row(case: Case, seed: int, est: dict[str, Any]) -> str:
    valid = min(est["slip_valid_fraction"].values())
    rmse = _tracks(est["slip_rmse"]) if valid > 0 else \
        f"not valid ({valid * 100:.0f} % of cycles)"
    latency = ", ".join(f"{k} {v:.2f}" for k, v in est["detection_latency_s"].items()
                        if v is not None) or "-"
    err, naive = est["distance_error_percent"], est["naive_distance_error_percent"]
    ratio = f"{abs(naive) / abs(err):.1f}x" if case.odometer and err != 0 else "-"
    nees = f"{est['nees_mean']:.2f}" if valid > 0 else "-"
    return (f"| {case.label} | {seed} | {_max_slip(est)} | {rmse} | {latency} | "
            f"{est['false_alarms']} | {err:+.3f} % | {naive:+.3f} % | {ratio} | {nees} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1], metavar="N")
    args = parser.parse_args(argv)
    jobs = [(case, seed) for seed in args.seeds for case in CASES]
    print("| scenario | seed | true max slip | slip RMSE A / B / C [points] | latency [s] "
          "| false alarms | distance error | naive error | naive / estimator | NEES |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = [pool.submit(_run, case, seed) for case, seed in jobs]
        for (case, seed), future in zip(jobs, futures, strict=True):
            print(row(case, seed, future.result()), flush=True)
            print(f"  done: {case.label}, seed {seed}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
