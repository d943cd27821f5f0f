"""``inpipe run``: the paper's scenario (or another) end to end in lockstep."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from hil.analysis.estimation import format_estimation
from hil.analysis.logfiles import supported_suffixes
from hil.analysis.plot import require_matplotlib
from hil.analysis.report import format_realtime, format_table
from hil.analysis.reports import WallClockFigures
from hil.cli.options import (
    add_bus_options,
    add_clock_option,
    add_map_option,
    add_mission_option,
    add_odometer_option,
    add_safety_options,
    add_scenario_options,
    apply_safety_options,
    check_outputs,
    interruptible,
    output_path,
    scenario_from_args,
    write_json_atomic,
)
from hil.runners.lockstep import run_lockstep
from inpipe.errors import ConfigError


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "run", help="run a traverse in lockstep and print the results table",
        description="Run the firmware model against the plant simulator over CAN in "
                    "lockstep (default: the paper's scenario on python-can's virtual bus).")
    add_scenario_options(parser)
    add_bus_options(parser)
    add_safety_options(parser)
    add_odometer_option(parser)
    add_clock_option(parser)
    add_map_option(parser)
    add_mission_option(parser)
    parser.add_argument("--log", type=output_path, metavar="FILE",
                        help="bus log; the suffix picks the format: "
                        f"{supported_suffixes()}")
    parser.add_argument("--json", type=output_path, metavar="FILE", help="JSON report")
    parser.add_argument("--plot", type=output_path, metavar="FILE.png",
                        help="plot of the track speeds against time with the theory")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    parser.set_defaults(func=_do_run)


def _do_run(args: argparse.Namespace) -> int:
    return interruptible(args, "inpipe run", _run)


def _run(args: argparse.Namespace, interrupt: Callable[[], bool]) -> int:
    check_outputs(args)
    if args.plot is not None:
        require_matplotlib()
    scenario = scenario_from_args(args)
    scenario = apply_safety_options(scenario, args)

    def progress(done: float, sim_time: float) -> None:
        print(f"  {done * 100:5.1f} % of travel, t = {sim_time:6.2f} s", file=sys.stderr,
              flush=True)

    if scenario.clock == "wall" and (args.interface != "virtual" or args.channel):
        raise ConfigError("--clock wall runs the three nodes in one process on the virtual "
                          "bus; on another interface run inpipe firmware, host and plant")
    if scenario.clock == "wall":
        from hil.runners.wallclock import run_wall

        result = run_wall(scenario, log_path=args.log,
                          progress=None if args.quiet else progress,
                          keep_series=args.plot is not None, stop=interrupt)
    else:
        result = run_lockstep(scenario, interface=args.interface, channel=args.channel,
                              log_path=args.log, bitrate=args.bitrate,
                              progress=None if args.quiet else progress,
                              keep_series=args.plot is not None, stop=interrupt)
    print(format_table(result.report))
    print(format_estimation(result.report.estimation))
    if isinstance(result.report.realtime, WallClockFigures):
        print(format_realtime(result.report.realtime))
    if args.json is not None:
        write_json_atomic(args.json, result.report.to_json(), "run-report")
    if args.plot is not None:
        from hil.analysis.plot import plot_run

        plot_run(result, args.plot)
    return 0 if result.report.completed else 3
