"""``inpipe run``: the paper's scenario (or another) end to end in lockstep."""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from hil.cli.options import (
    add_bus_options,
    add_map_option,
    add_odometer_option,
    add_scenario_options,
    output_path,
)
from hil.cli.safety_options import add_safety_options, apply_safety_options
from hil.estimation import format_estimation
from hil.lockstep import Scenario, run_lockstep
from hil.report import format_table
from inpipe.errors import ConfigError
from sim_plant import PAPER_ROBOT


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "run", help="run a traverse in lockstep and print the results table",
        description="Run the firmware model against the plant simulator over CAN in "
                    "lockstep (default: the paper's scenario on python-can's virtual bus).")
    add_scenario_options(parser)
    add_bus_options(parser)
    add_safety_options(parser)
    add_odometer_option(parser)
    add_map_option(parser)
    parser.add_argument("--log", type=output_path, metavar="FILE",
                        help="bus log; the suffix picks the format (.log candump, .asc, .blf)")
    parser.add_argument("--json", type=output_path, metavar="FILE", help="JSON report")
    parser.add_argument("--plot", type=output_path, metavar="FILE.png",
                        help="plot of the track speeds against time with the theory")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    parser.set_defaults(func=_do_run)


def _check_writable(path: Path | None) -> None:
    if path is None:
        return
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ConfigError(f"{path}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ConfigError(f"{path}: not writable")


def write_json_atomic(path: Path, data: dict[str, Any]) -> None:
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            json.dump(data, out, indent=2)
            out.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario of :func:`add_scenario_options`'s options (and
    :func:`add_odometer_option`'s where the command has it)."""
    params = PAPER_ROBOT.with_overrides(dict(args.param)) if args.param else PAPER_ROBOT
    return Scenario(network=args.network, orientation_deg=args.orientation,
                    differential=args.differential, seed=args.seed, params=params,
                    odometer=not getattr(args, "no_odometer", False),
                    map_matching=not getattr(args, "no_map", False))


def check_outputs(args: argparse.Namespace) -> None:
    for path in (args.log, args.json, getattr(args, "plot", None)):
        _check_writable(path)


def _do_run(args: argparse.Namespace) -> int:
    for path in (args.log, args.json, args.plot):
        _check_writable(path)
    if args.plot is not None and args.plot.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ConfigError(f"{args.plot}: plot suffix must be .png, .svg or .pdf")
    scenario = scenario_from_args(args)
    scenario = apply_safety_options(scenario, args)

    def progress(done: float, sim_time: float) -> None:
        print(f"  {done * 100:5.1f} % of travel, t = {sim_time:6.2f} s", file=sys.stderr,
              flush=True)

    try:
        result = run_lockstep(scenario, interface=args.interface, channel=args.channel,
                              log_path=args.log,
                              progress=None if args.quiet else progress)
    except BaseException:
        if args.log is not None and args.log.is_file():
            args.log.unlink()  # nothing half-written
        raise
    print(format_table(result.report))
    print(format_estimation(result.report))
    if args.json is not None:
        write_json_atomic(args.json, result.report)
    if args.plot is not None:
        from hil.plot import plot_run

        plot_run(result, args.plot)
    return 0 if result.report["outcome"] == "completed" else 3
