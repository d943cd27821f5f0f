"""The issue's inspection mission in lockstep (docs/operator.md): on each network, with
and without the odometer wheel, every stop's true position against its goal.

    python scripts/mission_table.py [--networks NAME ...] [--seed N]

Prints a Markdown table (one row per run: the stops' true minus requested positions).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil.mission import inspection_mission
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario, network_and_entry

NETWORKS = ("paper", "s-bend-horizontal", "bends-45-out-of-plane")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--networks", nargs="+", default=list(NETWORKS))
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    print("| network | odometer | outcome | fault | stop errors, true - goal [mm] "
          "(bend middle, end, entry) | worst [mm] | estimate - goal [mm] | "
          "mission time [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.networks:
        for odometer in (True, False):
            base = Scenario(network=name, odometer=odometer, seed=args.seed)
            network, entry = network_and_entry(base)
            scenario = Scenario(network=name, odometer=odometer, seed=args.seed,
                                mission=inspection_mission(network, entry))
            report = run_lockstep(scenario).report
            mission = report.mission
            assert mission is not None
            errors = [s.true_position_mm - s.goal_mm for s in mission.steps
                      if s.goal_mm is not None and s.true_position_mm is not None]
            worst = max((abs(e) for e in errors), default=float("nan"))
            seen = [s.position_mm - s.goal_mm for s in mission.steps
                    if s.goal_mm is not None and s.position_mm is not None]
            print(f"| {name} | {'yes' if odometer else 'no'} | {mission.outcome} | "
                  f"{report.firmware.fault} | {', '.join(f'{e:+.2f}' for e in errors)} | "
                  f"{worst:.2f} | {', '.join(f'{e:+.2f}' for e in seen)} | "
                  f"{mission.ended_s} |", flush=True)


if __name__ == "__main__":
    main()
