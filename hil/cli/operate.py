"""``inpipe operate``: the operator console in the terminal (textual, the ``operate``
extra): drive, stop, reverse, clear and re-arm, go to a distance, back out, watch the
robot live; against a simulated robot by default (docs/operator.md)."""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

from hil.cli.options import (
    add_map_option,
    add_node_bus_options,
    add_odometer_option,
    add_scenario_options,
    check_transmit,
    scenario_from_args,
)
from inpipe.errors import ConfigError


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "operate", help="the operator console: drive, go to a distance, back out, watch",
        description="An interactive operator console in the terminal. Without --interface "
                    "it drives a simulated robot (plant and firmware on the wall clock, "
                    "on python-can's virtual bus); with one, it is the host on that bus "
                    "(a real adapter needs --allow-transmit). Keys: a ARM, space DISARM, "
                    "up/down speed, s stop, r reverse, c clear and re-arm, g go to, b back "
                    "out, q quit.")
    add_scenario_options(parser)
    add_node_bus_options(parser)
    add_odometer_option(parser)
    add_map_option(parser)
    parser.set_defaults(func=_do_operate)


def _do_operate(args: argparse.Namespace) -> int:
    if args.interface is not None:
        check_transmit(args.interface, args.allow_transmit)
    try:
        from hil.console import OperatorConsole
    except ModuleNotFoundError as err:
        if err.name is None or not err.name.startswith("textual"):
            raise
        raise ConfigError("the console needs textual: pip install 'inpipe[operate]'"
                          ) from None
    from hil.operate import open_console

    scenario = dataclasses.replace(scenario_from_args(args), clock="wall")
    scenario.validate()
    parts = open_console(scenario, args.interface, args.channel, args.bitrate)
    return int(OperatorConsole(parts).run() or 0)
