"""The safety tables of docs/safety.md: every built-in fault plan over seeds, the fault-free runs
that must latch nothing, and the sliding / slick-climb scenarios.

    .venv/bin/python scripts/safety_table.py [--seeds 1-10] [--workers 2] [--json F]

Each case is a full lockstep traverse (``hil.runners.lockstep.run_lockstep``); cases run in
worker processes. Prints markdown tables; ``--json`` keeps every row.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dbc import load_codec  # noqa: E402
from hil.analysis.reports import as_json  # noqa: E402
from hil.cli.faults import seed_range  # noqa: E402
from hil.faults.campaign import (  # noqa: E402
    cell,
    row_for,
)
from hil.faults.plan import (  # noqa: E402
    BUILTIN_PLANS,
    FaultPlan,
    load_plan,
)
from hil.runners.lockstep import run_lockstep  # noqa: E402
from hil.scenario import Scenario  # noqa: E402
from sim_plant import PAPER_ROBOT  # noqa: E402

DIFFERENTIALS = ("three_output", "cascade", "locked")
SCENARIOS = {
    "paper, wall_friction = 0": dict(params={"wall_friction": 0.0}),
    "paper-slick-climb": dict(network=str(ROOT / "networks" / "paper-slick-climb.toml")),
    "paper-slick-climb, no odometer": dict(
        network=str(ROOT / "networks" / "paper-slick-climb.toml"), odometer=False),
}


def plan_case(plan: str, seed: int) -> dict[str, Any]:
    codec = load_codec()
    fault_plan = load_plan(plan, codec)
    scenario = Scenario(seed=seed, faults=fault_plan)
    row = row_for(fault_plan, run_lockstep(scenario, codec=codec), scenario)
    return dict(as_json(row))


def clean_case(differential: str, mu: float, seed: int) -> dict[str, Any]:
    result = run_lockstep(Scenario(seed=seed, differential=differential,
                                   orientation_deg=mu))
    r = result.report.to_json()
    return {"differential": differential, "mu": mu, "seed": seed, "outcome": r["outcome"],
            "fault": r["firmware"]["fault"], **r["safety"]}  # true speed and reverse


def scenario_case(name: str, seed: int) -> dict[str, Any]:
    spec = dict(SCENARIOS[name])
    params = replace(PAPER_ROBOT, **spec.pop("params", {}))
    # the empty plan: nothing injected, but the report gets its faults section
    r = run_lockstep(Scenario(seed=seed, params=params, faults=FaultPlan("none"),
                              **spec)).report.to_json()
    return {"scenario": name, "seed": seed, "outcome": r["outcome"],
            "fault": r["firmware"]["fault"], "final_position_mm": r["final_position_mm"],
            "fault_latched_s": r["faults"]["fault_latched_s"], **r["safety"]}


def run(jobs: Iterable[tuple[Any, ...]], workers: int, out: Path | None) -> list[dict[str, Any]]:
    """Run the cases; each finished row is appended to ``out`` (JSON lines) at once."""
    rows = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(fn, *args) for fn, *args in jobs]
        for k, future in enumerate(as_completed(futures), 1):
            rows.append(future.result())
            if out is not None:
                with out.open("a", encoding="utf-8") as f:
                    f.write(json.dumps(rows[-1]) + "\n")
            print(f"  {k}/{len(futures)} cases", file=sys.stderr, flush=True)
    return rows


def plan_table(rows: list[dict[str, Any]]) -> str:
    out = ["| plan | seeds | outcomes | faults latched | max t fault [s] | max t safe [s] "
           "| injected frames (ok / ok while driving / rejected) | collateral "
           "| max true speed [mm/s] "
           "| max reverse [mm] | drove without ARM |",
           "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for plan in BUILTIN_PLANS:
        mine = [r for r in rows if r["plan"] == plan]
        if not mine:
            continue
        outcomes: dict[str, int] = {}
        for r in mine:
            outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
        times = [r["time_to_fault_s"] for r in mine if r["time_to_fault_s"] is not None]
        safe = [r["time_to_safe_state_s"] for r in mine
                if r["time_to_safe_state_s"] is not None]
        out.append("| " + " | ".join([
            plan, str(len(mine)), ", ".join(f"{k} {v}" for k, v in sorted(outcomes.items())),
            ", ".join(sorted({r["fault"] for r in mine})),
            cell(max(times) if times else None), cell(max(safe) if safe else None),
            f"{sum(r['injected_frames'] for r in mine)} "
            f"({sum(r['injected_accepted'] for r in mine)} / "
            f"{sum(r.get('injected_accepted_driving', 0) for r in mine)} / "
            f"{sum(r['injected_rejected'] for r in mine)})",
            str(sum(r["collateral_rejected"] for r in mine)),
            cell(max(r["max_true_speed_mm_s"] for r in mine)),
            cell(max(r["max_reverse_mm"] for r in mine)),
            str(any(r["drove_without_arm"] for r in mine)).lower()]) + " |")
    return "\n".join(out)


def clean_table(rows: list[dict[str, Any]]) -> str:
    out = ["| differential | mu | seeds | completed | faults latched | max true speed [mm/s] "
           "| max reverse [mm] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for diff in DIFFERENTIALS:
        for mu in (0.0, 30.0, 60.0):
            mine = [r for r in rows if r["differential"] == diff and r["mu"] == mu]
            if not mine:
                continue
            faults = sorted({r["fault"] for r in mine})
            out.append(f"| {diff} | {mu:g} | {len(mine)} | "
                       f"{sum(r['outcome'] == 'completed' for r in mine)} | "
                       f"{', '.join(faults)} | "
                       f"{cell(max(r['max_true_speed_mm_s'] for r in mine))} | "
                       f"{cell(max(r['max_reverse_mm'] for r in mine))} |")
    return "\n".join(out)


def scenario_table(rows: list[dict[str, Any]]) -> str:
    out = ["| scenario | seed | outcome | fault | latched at [s] | max reverse [mm] "
           "| final position [mm] |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in sorted(rows, key=lambda r: (r["scenario"], r["seed"])):
        out.append(f"| {r['scenario']} | {r['seed']} | {r['outcome']} | {r['fault']} | "
                   f"{cell(r['fault_latched_s'])} | {cell(r['max_reverse_mm'])} | "
                   f"{cell(r['final_position_mm'])} |")
    return "\n".join(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=seed_range, default=seed_range("1-10"), metavar="A-B")
    parser.add_argument("--clean-seeds", type=seed_range, default=None, metavar="A-B",
                        help="seeds of the fault-free runs (default: --seeds)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--only", choices=("plans", "clean", "scenarios"), action="append")
    parser.add_argument("--plans", nargs="+", default=list(BUILTIN_PLANS), metavar="PLAN")
    parser.add_argument("--json", type=Path, default=None,
                        help="append every row to this file as a JSON line")
    parser.add_argument("--from-json", type=Path, default=None,
                        help="print the tables of rows already in this file; run nothing")
    args = parser.parse_args()
    only = set(args.only or ("plans", "clean", "scenarios"))
    if args.from_json is not None:
        rows = [json.loads(line) for line in
                args.from_json.read_text(encoding="utf-8").splitlines() if line]
        print_tables(rows, only)
        return 0
    jobs: list[tuple[Any, ...]] = []
    if "plans" in only:
        jobs += [(plan_case, p, s) for p in args.plans for s in args.seeds]
    if "clean" in only:
        jobs += [(clean_case, d, mu, s) for d in DIFFERENTIALS for mu in (0.0, 30.0, 60.0)
                 for s in (args.clean_seeds or args.seeds)]
    if "scenarios" in only:
        jobs += [(scenario_case, n, 1) for n in SCENARIOS]
    print_tables(run(jobs, args.workers, args.json), only)
    return 0


def print_tables(rows: list[dict[str, Any]], only: set[str]) -> None:
    if "plans" in only:
        print(plan_table([r for r in rows if "plan" in r]), end="\n\n")
    if "clean" in only:
        print(clean_table([r for r in rows if "differential" in r]), end="\n\n")
    if "scenarios" in only:
        print(scenario_table([r for r in rows if "scenario" in r]))


if __name__ == "__main__":
    sys.exit(main())
