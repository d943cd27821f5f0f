"""``inpipe firmware``: the firmware model as its own process, serving a CAN bus.

It handles frames as they arrive and steps on each SIM_Sync (lockstep); its SYNC
watchdog latches SYNC_TIMEOUT and brakes when SIM_Sync stops, then it exits (see
:mod:`hil.distributed` for the exit statuses).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from hil.buses import open_bus
from hil.cli.options import (
    add_map_option,
    add_node_bus_options,
    add_scenario_options,
    add_serve_options,
)
from hil.cli.run import scenario_from_args
from hil.cli.safety_options import check_transmit
from hil.distributed import ServeTimeouts, serve_firmware
from hil.lockstep import make_firmware, prepare_run


def add_subparser(subparsers: Any) -> None:
    parser = subparsers.add_parser(
        "firmware", help="the firmware node alone, serving the bus until SIM_Sync stops",
        description="Serve the firmware model on a CAN bus (multi-process lockstep). The "
                    "scenario options configure it as 'inpipe run' does (calibration from "
                    "--param, estimator from --network and --differential).")
    add_scenario_options(parser)
    add_map_option(parser)
    add_node_bus_options(parser)
    add_serve_options(parser)
    parser.set_defaults(func=_do_firmware)


def _do_firmware(args: argparse.Namespace) -> int:
    check_transmit(args.interface, args.allow_transmit)
    scenario = scenario_from_args(args)
    setup = prepare_run(scenario, None, None)
    bus = open_bus(args.interface, args.channel, args.bitrate, receive_own_messages=False)
    try:
        firmware = make_firmware(scenario, setup.params, setup.network, setup.codec, bus)
        print(f"inpipe firmware: listening on {bus.channel_info}", file=sys.stderr, flush=True)
        return serve_firmware(firmware, bus, timeouts=ServeTimeouts(args.start_timeout,
                                                                    args.idle_timeout))
    finally:
        bus.shutdown()
