"""Margins of the firmware's value checks in fault-free runs (docs/value-plausibility.md).

    python scripts/value_margins.py [--set sweep networks plans estimator wall]
                                    [--seeds 1-10] [--jobs 2] [--json FILE]

Runs each case to its end (lockstep on the virtual bus; ``wall``: the wall-clock runner)
and reads, for every rule of the value checks (``Plausibility.margins``), the worst its
value came to its bound. Prints one markdown table per set: for each rule the worst
ratio over the set's runs (value / bound for an upper bound, bound / value for a lower
one; 1 or more would fire), the value and bound there and the run it came from; then
the runs that did not complete or latched a fault.

Sets: ``sweep`` every differential at orientations 0/30/60 for each seed; ``networks``
every built-in network (seed 1; ``--skip`` names networks to leave out);
``plans`` the fault plans that must not stop the robot (drop5-flip1, jitter) for each
seed; ``estimator`` the estimator's slip scenarios (scripts/estimation_table.py), seed
1, with and without the map; ``wall`` tests/data/short.toml on the wall clock.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

from dbc import load_codec
from firmware_model.plausibility import Margin
from hil.faults.plan import load_plan
from hil.scenario import Scenario

ROOT = Path(__file__).resolve().parents[1]
NETWORKS = ROOT / "sim_plant" / "networks"
DIFFERENTIALS = ("three_output", "cascade", "locked")
ORIENTATIONS = (0.0, 30.0, 60.0)
PLANS = ("drop5-flip1", "jitter")
#: The estimator's slip scenarios (scripts/estimation_table.py CASES): network,
#: orientation, differential, odometer wheel.
ESTIMATOR_CASES = (
    ("paper", 0.0, "three_output", True), ("paper", 30.0, "three_output", True),
    ("paper", 60.0, "three_output", True), ("paper-oil-patch", 0.0, "three_output", True),
    ("paper-oil-patch", 0.0, "three_output", False),
    ("paper-weak-preload", 0.0, "three_output", True),
    ("paper-weak-preload", 0.0, "three_output", False), ("paper", 0.0, "cascade", True),
    ("paper", 0.0, "locked", True), ("paper", 0.0, "locked", False),
    ("paper", 0.0, "three_output", False),
)
SETS = ("sweep", "networks", "plans", "estimator", "wall")


@dataclass(frozen=True)
class Case:
    label: str
    network: str = "paper"
    orientation_deg: float = 0.0
    differential: str = "three_output"
    seed: int = 1
    odometer: bool = True
    map_matching: bool = True
    faults: str | None = None
    clock: str = "sim"


@dataclass
class Outcome:
    case: Case
    outcome: str
    fault: str
    margins: dict[str, Margin] = field(default_factory=dict)


def cases(name: str, seeds: Sequence[int], skip: Sequence[str]) -> list[Case]:
    if name == "sweep":
        return [Case(f"{d} mu {mu:g} seed {s}", differential=d, orientation_deg=mu, seed=s)
                for d in DIFFERENTIALS for mu in ORIENTATIONS for s in seeds]
    if name == "networks":
        return [Case(path.stem, network=path.stem) for path in sorted(NETWORKS.glob("*.toml"))
                if path.stem not in skip]
    if name == "plans":
        return [Case(f"{plan} seed {s}", faults=plan, seed=s) for plan in PLANS for s in seeds]
    if name == "estimator":
        return [Case(f"{net} mu {mu:g} {d}{'' if odo else ' no-odometer'}"
                     f"{'' if mapped else ' no-map'}", network=net, orientation_deg=mu,
                     differential=d, odometer=odo, map_matching=mapped)
                for net, mu, d, odo in ESTIMATOR_CASES for mapped in (True, False)]
    if name == "wall":
        return [Case("short.toml wall clock", network=str(ROOT / "tests" / "data" /
                                                          "short.toml"), clock="wall")]
    raise ValueError(f"unknown set {name!r} (choose from {', '.join(SETS)})")


def run(case: Case) -> Outcome:
    faults = None if case.faults is None else load_plan(case.faults, load_codec())
    scenario = Scenario(network=case.network, orientation_deg=case.orientation_deg,
                        differential=case.differential, seed=case.seed,
                        odometer=case.odometer, map_matching=case.map_matching,
                        faults=faults, clock=case.clock)
    if case.clock == "wall":
        from hil.runners.wallclock import run_wall
        result = run_wall(scenario)
    else:
        from hil.runners.lockstep import run_lockstep
        result = run_lockstep(scenario)
    fw = result.firmware
    return Outcome(case, result.report.outcome, fw.fault.value,
                   dict(fw.plausibility.margins))


def table(name: str, outcomes: Sequence[Outcome]) -> str:
    worst: dict[str, tuple[Margin, str]] = {}
    for out in outcomes:
        for rule, m in out.margins.items():
            if rule not in worst or m.ratio > worst[rule][0].ratio:
                worst[rule] = (m, out.case.label)
    lines = [f"### {name}: {len(outcomes)} runs", "",
             "| rule | worst ratio | value | bound | run |", "| --- | --- | --- | --- | --- |"]
    for rule in sorted(worst):
        m, label = worst[rule]
        lines.append(f"| {rule} | {m.ratio:.3f} | {m.value:.4g} | {m.bound:.4g} | {label} |")
    bad = [o for o in outcomes if o.outcome != "completed" or o.fault != "NONE"]
    lines += ["", f"not completed or faulted: {len(bad)}"]
    lines += [f"- {o.case.label}: {o.outcome}, {o.fault}" for o in bad]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--set", nargs="+", choices=SETS, default=list(SETS), dest="sets")
    parser.add_argument("--seeds", default="1-10", help="A-B (default 1-10)")
    parser.add_argument("--skip", nargs="*", default=["pipeline-1km"],
                        help="networks to leave out (default: pipeline-1km)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="every run's margins as JSON")
    args = parser.parse_args(argv)
    first, _, last = args.seeds.partition("-")
    seeds = range(int(first), int(last or first) + 1)
    everything: dict[str, list[Outcome]] = {}
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        for name in args.sets:
            todo = cases(name, seeds, args.skip)
            # the wall-clock run alone: it keeps its deadlines only with a core to itself
            outcomes = [run(c) for c in todo] if name == "wall" else list(pool.map(run, todo))
            everything[name] = outcomes
            sys.stdout.write(table(name, outcomes) + "\n")
            sys.stdout.flush()
    if args.json is not None:
        args.json.write_text(json.dumps({name: [
            {"case": asdict(o.case), "outcome": o.outcome, "fault": o.fault,
             "margins": {k: asdict(m) for k, m in o.margins.items()}} for o in outs]
            for name, outs in everything.items()}, indent=1) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
