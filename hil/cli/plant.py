"""``inpipe plant``: the plant simulator as its own process; owns the lockstep clock.

Start ``inpipe firmware`` and ``inpipe host`` on the same bus first (see
:mod:`hil.runners.processes` for the protocol, the timeouts and the exit statuses).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from dbc import load_codec
from hil.analysis.logfiles import supported_suffixes
from hil.analysis.report import format_realtime, format_table
from hil.analysis.reports import WallClockFigures
from hil.buses import open_node_bus
from hil.cli.options import (
    add_clock_option,
    add_mission_option,
    add_node_bus_options,
    add_odometer_option,
    add_scenario_options,
    check_outputs,
    check_transmit,
    interruptible,
    node_bus_kwargs,
    output_path,
    positive_seconds,
    say_stderr,
    scenario_from_args,
    write_json_atomic,
)
from hil.runners.interrupt import handle_signals
from hil.runners.processes import PlantTimeouts, run_plant
from inpipe.errors import ConfigError


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "plant", help="the plant node alone (multi-process lockstep; start firmware and "
                      "host first)",
        description="Run the plant simulator as one node of a multi-process lockstep run: "
                    "it sends the sensor, truth and SIM_Sync frames, waits for the "
                    "firmware's motor command (and the host's command when due), and "
                    "writes the same log and report as 'inpipe run'.")
    add_scenario_options(parser)
    add_odometer_option(parser)
    add_node_bus_options(parser)
    parser.add_argument("--log", type=output_path, metavar="FILE",
                        help="bus log; the suffix picks the format: "
                        f"{supported_suffixes()}")
    parser.add_argument("--json", type=output_path, metavar="FILE", help="JSON report")
    parser.add_argument("--firmware-timeout", type=positive_seconds, default=2.0, metavar="S",
                        help="wall seconds to wait for the firmware's motor command of a "
                             "cycle before braking and ending the run (default 2)")
    parser.add_argument("--start-timeout", type=positive_seconds, default=30.0, metavar="S",
                        help="--clock wall: wall seconds to wait for the firmware's first "
                             "motor command (nodes started together; default 30)")
    parser.add_argument("--host-timeout", type=positive_seconds, default=2.0, metavar="S",
                        help="wall seconds to wait for a due host command before going on "
                             "without the host (default 2)")
    parser.add_argument("--realtime", action="store_true",
                        help="pace the cycles on the wall clock (one control period each) "
                             "and report the period jitter and deadline misses")
    add_clock_option(parser)
    add_mission_option(parser)
    parser.add_argument("--robot-frames-only", action="store_true",
                        help="send only what the robot sends: no SIM_* frame (no SYNC, no "
                             "truth); needs --clock wall")
    parser.add_argument("--wait-stdin", action="store_true",
                        help="once the bus is open, print 'ready' on stderr and start the "
                             "run only when a line arrives on stdin (lets a harness start "
                             "all three nodes at once)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    parser.set_defaults(func=_do_plant)


def _do_plant(args: argparse.Namespace) -> int:
    return interruptible(args, "inpipe plant", _plant)


def _plant(args: argparse.Namespace, interrupt: Callable[[], bool]) -> int:
    check_transmit(args.interface, args.allow_transmit)
    check_outputs(args)
    scenario = scenario_from_args(args)

    def progress(done: float, sim_time: float) -> None:
        print(f"  {done * 100:5.1f} % of travel, t = {sim_time:6.2f} s", file=sys.stderr,
              flush=True)

    if scenario.clock == "wall" and args.realtime:
        raise ConfigError("--realtime paces the lockstep; with --clock wall the plant "
                          "always runs in real time")
    scenario.validate()
    bus = open_node_bus("PLANT", load_codec(), args.interface, args.channel, args.bitrate,
                        **node_bus_kwargs(args))
    try:
        if args.wait_stdin:
            print("inpipe plant: ready", file=sys.stderr, flush=True)
            with handle_signals(polled=False):  # nothing recorded yet: a signal ends it
                sys.stdin.readline()
        if scenario.clock == "wall":
            from hil.runners.wallclock import run_plant_wall

            report = run_plant_wall(scenario, bus, log_path=args.log,
                                    firmware_timeout_s=args.firmware_timeout,
                                    start_timeout_s=args.start_timeout,
                                    progress=None if args.quiet else progress,
                                    stop=interrupt)
        else:
            report = run_plant(scenario, bus, log_path=args.log,
                               timeouts=PlantTimeouts(args.firmware_timeout,
                                                      args.host_timeout),
                               realtime=args.realtime,
                               progress=None if args.quiet else progress,
                               say=say_stderr("inpipe plant"), stop=interrupt)
    finally:
        bus.shutdown()
    print(format_table(report, "inpipe plant"))
    if isinstance(report.realtime, WallClockFigures):
        print(format_realtime(report.realtime))
    if args.json is not None:
        write_json_atomic(args.json, report.to_json(), "run-report")
    if report.error is not None and not interrupt():
        print(f"inpipe plant: error: {report.error}", file=sys.stderr)
        return 1
    return 0 if report.completed else 3
