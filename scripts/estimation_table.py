"""Print the estimation tables of docs/estimation.md (markdown) from fresh lockstep runs.

    python scripts/estimation_table.py [--seeds 1 2 3] > /tmp/estimation.md
    python scripts/estimation_table.py --table faults --seeds 1 2 3 4 5 6 7 8 9 10
    python scripts/estimation_table.py --table map --seeds 1 2 3 [--networks-every-seed]

``slip`` (the default): every slip scenario (the paper at mu 0, 30, 60; the oil patch
and the weak preload, with and without the odometer wheel; the cascade and locked
drives, the locked one also without the wheel). ``faults``: the paper traverse under
the fault plans ``drop5-flip1`` and ``jitter`` (``--plans`` for others), with and
without the map (``--no-map``: without only). ``map``: map-matched localisation in
every paper scenario with and without the odometer wheel, and (at the first seed) in
the networks of other geometry. One row per scenario and seed, with the figures of the
run report's ``estimation`` section, on the virtual bus. Runs two at a time (the
machines have 2 cores).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

from dbc import load_codec
from hil.analysis.reports import EstimationFigures
from hil.faults.plan import load_plan
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario

NETWORKS = Path(__file__).resolve().parents[1] / "sim_plant" / "networks"


@dataclass(frozen=True)
class Case:
    label: str
    network: str = "paper"
    orientation_deg: float = 0.0
    differential: str = "three_output"
    odometer: bool = True
    faults: str | None = None
    map_matching: bool = True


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
    Case("locked, `--no-odometer`", differential="locked", odometer=False),
    Case("paper, `--no-odometer`", odometer=False),
)
#: The paper scenarios of the map table (each also without the odometer wheel), then
#: the networks of other geometry.
MAP_CASES = (
    Case("paper, mu 0"),
    Case("paper, mu 30", orientation_deg=30.0),
    Case("paper, mu 60", orientation_deg=60.0),
    Case("oil patch", "paper-oil-patch"),
    Case("weak preload", "paper-weak-preload"),
    Case("cascade", differential="cascade"),
    Case("locked", differential="locked"),
)
OTHER_NETWORKS = (
    Case("bends-45-out-of-plane", "bends-45-out-of-plane"),
    Case("bends-45-out-of-plane, mu 45", "bends-45-out-of-plane", orientation_deg=45.0),
    Case("s-bend-horizontal", "s-bend-horizontal"),
)
FAULT_PLANS = ("drop5-flip1", "jitter")


@dataclass(frozen=True)
class Result:
    """A run's outcome and its estimation section (with truth)."""

    outcome: str
    est: EstimationFigures


def _run(case: Case, seed: int) -> Result:
    network: str | Path = case.network if case.network == "paper" else \
        NETWORKS / f"{case.network}.toml"
    plan = None if case.faults is None else load_plan(case.faults, load_codec())
    scenario = Scenario(network=network, orientation_deg=case.orientation_deg,
                        differential=case.differential, seed=seed, odometer=case.odometer,
                        faults=plan, map_matching=case.map_matching)
    report = run_lockstep(scenario).report
    if not isinstance(report.estimation, EstimationFigures):
        raise SystemExit(f"{case.label}, seed {seed}: no estimates against the truth")
    return Result(report.outcome, report.estimation)


def _tracks(values: Mapping[str, float | None], scale: float = 100.0) -> str:
    return " / ".join("-" if v is None else f"{v * scale:.2f}" for v in values.values())


def _max_slip(est: EstimationFigures) -> str:
    slips = {k: v for k, v in est.max_true_abs_slip.items() if v is not None}
    if max(slips.values()) - min(slips.values()) < 0.01:
        return f"{max(slips.values()):.3f} (all)"
    worst = max(slips, key=lambda k: slips[k])
    return f"{worst} {slips[worst]:.3f}"


def _rmse(est: EstimationFigures) -> str:
    valid = min(est.slip_valid_fraction.values())
    return _tracks(est.slip_rmse) if valid > 0 else \
        f"not valid ({valid * 100:.0f} % of cycles)"


def _nees(est: EstimationFigures) -> str:
    return "-" if est.nees_mean is None else f"{est.nees_mean:.2f}"


SLIP_HEADER = ("| scenario | seed | true max slip | slip RMSE A / B / C [points] | latency [s] "
               "| false alarms | distance error | naive error | naive / estimator | NEES |")


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{value:+.3f} %"


def slip_row(case: Case, seed: int, run: Result) -> str:
    est = run.est
    latency = ", ".join(f"{k} {v:.2f}" for k, v in est.detection_latency_s.items()
                        if v is not None) or "-"
    err, naive = est.distance_error_percent, est.naive_distance_error_percent
    ratio = f"{abs(naive) / abs(err):.1f}x" if case.odometer and err and naive is not None \
        else "-"
    return (f"| {case.label} | {seed} | {_max_slip(est)} | {_rmse(est)} | {latency} | "
            f"{est.false_alarms} | {_percent(err)} | {_percent(naive)} | {ratio} | "
            f"{_nees(est)} |")


FAULT_HEADER = ("| plan | map | seed | outcome | estimator distance error | slip RMSE A / B / C "
                "[points] | valid A / B / C [%] | false alarms | NEES |")


def fault_row(case: Case, seed: int, run: Result) -> str:
    est = run.est
    return (f"| {case.faults} | {'yes' if case.map_matching else 'no'} | {seed} | "
            f"{run.outcome} | {_percent(est.distance_error_percent)} | {_rmse(est)} | "
            f"{_tracks(est.slip_valid_fraction, 100.0)} | {est.false_alarms} | "
            f"{_nees(est)} |")


MAP_HEADER = ("| scenario | odometer | seed | final distance error [mm] | error after each "
              "bend exit [mm] | segment correct [%] | map events |")


def map_row(case: Case, seed: int, run: Result) -> str:
    est = run.est
    on_network, matching = est.map.network, est.map.matching
    exits = " / ".join("-" if e.error_mm is None else f"{e.error_mm:+.2f}"
                       for e in (() if on_network is None
                                 else on_network.distance_error_after_exit_mm))
    events: dict[str, int] = {}
    for event in () if matching is None else matching.map_events:
        events[event.event] = events.get(event.event, 0) + 1
    listed = ", ".join(f"{n} {k.lower()}" for k, n in events.items()) or "-"
    seg = None if on_network is None else on_network.segment_correct_percent
    return (f"| {case.label} | {'yes' if case.odometer else 'no'} | {seed} | "
            f"{est.distance_error_mm:+.2f} | {exits} | "
            f"{'-' if seg is None else f'{seg:.2f}'} | {listed} |")


def _jobs(table: str, seeds: Sequence[int], plans: Sequence[str],
          with_map: bool = True, networks_every_seed: bool = False,
          ) -> list[tuple[Case, int]]:
    if table == "slip":
        return [(case, seed) for seed in seeds for case in CASES]
    if table == "faults":
        cases = [Case(f"paper, {plan}", faults=plan, map_matching=m)
                 for m in (False, True) for plan in plans]
        if not with_map:
            cases = [c for c in cases if not c.map_matching]
        return [(case, seed) for case in cases for seed in seeds]
    cases = [c for case in MAP_CASES for c in (case, replace(case, odometer=False))]
    jobs = [(case, seed) for case in cases for seed in seeds]
    # the networks of other geometry at the first seed (every seed on request)
    other_seeds = seeds if networks_every_seed else seeds[:1]
    return jobs + [(c, seed) for case in OTHER_NETWORKS
                   for c in (case, replace(case, odometer=False)) for seed in other_seeds]


TABLES: dict[str, tuple[str, Callable[[Case, int, Result], str]]] = {
    "slip": (SLIP_HEADER, slip_row),
    "faults": (FAULT_HEADER, fault_row),
    "map": (MAP_HEADER, map_row),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[1], metavar="N")
    parser.add_argument("--table", choices=tuple(TABLES), default="slip")
    parser.add_argument("--plans", nargs="+", default=list(FAULT_PLANS), metavar="PLAN",
                        help="fault plans of the faults table (default: drop5-flip1 jitter)")
    parser.add_argument("--no-map", action="store_true",
                        help="faults table: only the runs without the map")
    parser.add_argument("--networks-every-seed", action="store_true",
                        help="map table: the networks of other geometry at every seed, "
                             "not only the first")
    args = parser.parse_args(argv)
    header, row = TABLES[args.table]
    jobs = _jobs(args.table, args.seeds, args.plans, not args.no_map,
                 args.networks_every_seed)
    print(header)
    print("|" + " --- |" * header.count(" | ") + " --- |")
    with ProcessPoolExecutor(max_workers=2) as pool:
        futures = [pool.submit(_run, case, seed) for case, seed in jobs]
        for (case, seed), future in zip(jobs, futures, strict=True):
            print(row(case, seed, future.result()), flush=True)
            print(f"  done: {case.label}, seed {seed}", file=sys.stderr, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
