"""``inpipe faults``: the traverse under a matrix of fault plans, as a table."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from dbc import load_codec
from hil.analysis.reports import as_json
from hil.cli.options import interruptible, output_path, write_json_atomic
from hil.faults.campaign import format_campaign, run_campaign
from hil.faults.plan import BUILTIN_PLANS, load_plan
from hil.outputs import check_writable
from hil.scenario import Scenario
from inpipe.errors import ConfigError


def seed_range(text: str) -> list[int]:
    """``A-B`` (or ``A``): the seeds A..B."""
    first, _, last = text.partition("-")
    try:
        seeds = list(range(int(first), int(last or first) + 1))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a seed range A-B: {text!r}") from None
    if not seeds or seeds[0] < 0:
        raise argparse.ArgumentTypeError(f"not a seed range A-B with 0 <= A <= B: {text!r}")
    return seeds


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "faults", help="run the traverse under a matrix of fault plans",
        description="Run the traverse once per fault plan (built-in names or plan TOML "
                    "files) in lockstep on the virtual bus and print a table.")
    parser.add_argument("plans", nargs="*", metavar="PLAN",
                        help=f"fault plans (default: {' '.join(BUILTIN_PLANS)})")
    parser.add_argument("--network", default="paper", metavar="FILE",
                        help="pipe network TOML file, or a built-in name (default: paper)")
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument("--seed", type=int, default=1, help="seed (default 1)")
    seeds.add_argument("--seeds", type=seed_range, metavar="A-B",
                       help="run every plan for each seed from A to B (a row per run)")
    parser.add_argument("--start", type=float, default=None, metavar="S",
                        help="move the timed faults to begin at S simulated seconds")
    parser.add_argument("--json", type=output_path, metavar="FILE",
                        help="write the rows as a JSON list")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    parser.set_defaults(func=_do_faults)


def _do_faults(args: argparse.Namespace) -> int:
    return interruptible(args, "inpipe faults", _faults)


def _faults(args: argparse.Namespace, interrupt: Callable[[], bool]) -> int:
    if args.json is not None:
        check_writable(args.json)
    if args.seed < 0:
        raise ConfigError(f"seed must be >= 0, got {args.seed}")
    codec = load_codec()
    plans = [load_plan(p, codec) for p in (args.plans or BUILTIN_PLANS)]
    rows = []
    for seed in args.seeds or [args.seed]:
        if interrupt():
            break
        base = Scenario(network=args.network, seed=seed)
        base.validate()

        def progress(name: str, seed: int = seed) -> None:
            print(f"  running plan {name} (seed {seed}) ...", file=sys.stderr, flush=True)

        rows += run_campaign(plans, base, start_s=args.start, codec=codec,
                             progress=None if args.quiet else progress, stop=interrupt)
    print(format_campaign(rows))
    if args.json is not None:
        write_json_atomic(args.json, as_json(rows), "faults")
    return 0 if all(r.outcome != "failed" for r in rows) else 3
