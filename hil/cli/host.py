"""``inpipe host``: the operator node as its own process: arms the firmware and commands
the scenario's target speed, paced by SIM_Sync (``--clock sim``) or by its own command
period (``--clock wall``), until SIM_Sync (the bus) stops."""

from __future__ import annotations

import argparse
import sys
from typing import Any

import can

from dbc import load_codec
from hil.buses import describe_bus, open_node_bus
from hil.cli.options import (
    add_clock_option,
    add_node_bus_options,
    add_scenario_options,
    add_serve_options,
    check_transmit,
    node_bus_kwargs,
    say_stderr,
    scenario_from_args,
)
from hil.nodes import HostNode
from hil.runners.interrupt import Interrupted, handle_signals, interrupted_line
from hil.runners.processes import ServeTimeouts, serve_host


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
    parser.set_defaults(func=_do_host)


def _do_host(args: argparse.Namespace) -> int:
    check_transmit(args.interface, args.allow_transmit)
    scenario = scenario_from_args(args)
    scenario.validate()
    codec = load_codec()
    bus = open_node_bus("HOST", codec, args.interface, args.channel, args.bitrate,
                        **node_bus_kwargs(args))
    try:
        host = HostNode(bus, codec, scenario.target)
        with handle_signals(polled=False):
            try:
                return _serve(args, scenario.clock, host, bus)
            except Interrupted as err:
                print(interrupted_line("inpipe host", err.signum,
                                       f"firmware last seen {host.fw_state or 'never'}"),
                      file=sys.stderr, flush=True)
                return err.exit_status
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
