"""``inpipe host``: the operator node as its own process: arms the firmware and commands
the scenario's target speed, paced by SIM_Sync (``--clock sim``) or by its own command
period (``--clock wall``), until SIM_Sync (the bus) stops."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import can

from dbc import load_codec
from hil.analysis.reports import HostMissionReport, as_json
from hil.buses import describe_bus, open_node_bus
from hil.cli.options import (
    add_clock_option,
    add_mission_option,
    add_node_bus_options,
    add_scenario_options,
    add_serve_options,
    check_transmit,
    node_bus_kwargs,
    output_path,
    say_stderr,
    scenario_from_args,
    write_json_atomic,
)
from hil.mission import format_mission, mission_report
from hil.nodes import HostNode
from hil.outputs import check_writable
from hil.runners.interrupt import Interrupted, handle_signals, interrupted_line
from hil.runners.processes import ServeTimeouts, serve_host
from hil.scenario import standalone_mission_host
from inpipe.errors import ConfigError


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "host", help="the host node alone, serving the bus until SIM_Sync stops",
        description="Serve the host (operator) on a CAN bus (multi-process lockstep): arm "
                    "the firmware, then command the scenario's target speed (the paper's "
                    "nominal speed from the parameters, see --param).")
    add_scenario_options(parser)
    add_node_bus_options(parser)
    add_serve_options(parser)
    add_clock_option(parser)
    add_mission_option(parser)
    parser.add_argument("--json", type=output_path, metavar="FILE",
                        help="JSON report of the mission's steps (with --mission)")
    parser.set_defaults(func=_do_host)


def _do_host(args: argparse.Namespace) -> int:
    check_transmit(args.interface, args.allow_transmit)
    scenario = scenario_from_args(args)
    scenario.validate()
    if args.json is not None:
        if scenario.mission is None:
            raise ConfigError("--json writes the mission's report: give --mission FILE")
        check_writable(args.json, "JSON report")
    codec = load_codec()
    bus = open_node_bus("HOST", codec, args.interface, args.channel, args.bitrate,
                        **node_bus_kwargs(args))
    try:
        host = HostNode(bus, codec, scenario.target) if scenario.mission is None else \
            standalone_mission_host(scenario, scenario.mission, codec, bus)
        with handle_signals(polled=False):
            try:
                status = _serve(args, scenario.clock, host, bus)
            except Interrupted as err:
                print(interrupted_line("inpipe host", err.signum,
                                       f"firmware last seen {host.fw_state or 'never'}"),
                      file=sys.stderr, flush=True)
                return err.exit_status
        return _finish(status, host, args)
    finally:
        bus.shutdown()


def _serve(args: argparse.Namespace, clock: str, host: HostNode, bus: can.BusABC) -> int:
    print(f"inpipe host: listening on "
          f"{describe_bus(bus, args.interface, args.channel)}", file=sys.stderr, flush=True)
    if clock == "wall":
        from hil.runners.wallclock import serve_host_wall

        return serve_host_wall(host, bus, start_s=args.start_timeout,
                               idle_s=args.idle_timeout, say=say_stderr("inpipe host"))
    return serve_host(host, bus, timeouts=ServeTimeouts(args.start_timeout,
                                                        args.idle_timeout))


def _finish(status: int, host: HostNode, args: argparse.Namespace) -> int:
    """The mission's table and JSON report; exit 3 when the mission did not complete."""
    report = mission_report(host)
    if report is None:
        return status
    print(format_mission(report))
    if args.json is not None:
        write_json_atomic(args.json, as_json(HostMissionReport(report)), "host-mission")
    return status if status != 0 or report.outcome == "completed" else 3
