"""``inpipe firmware``: the firmware model as its own process, serving a CAN bus.

``--clock sim`` (lockstep): it handles frames as they arrive and steps on each SIM_Sync;
its SYNC watchdog latches SYNC_TIMEOUT and brakes when SIM_Sync stops, then it exits (see
:mod:`hil.runners.processes` for the exit statuses). ``--clock wall``: it runs its own control
period on the monotonic clock (the robot's prototype bus needs no SIM_Sync) and exits
once the bus has been silent for ``--idle-timeout`` (:mod:`hil.runners.wallclock`).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import can

from firmware_model import Firmware
from hil.buses import describe_bus, open_node_bus
from hil.cli.options import (
    add_clock_option,
    add_map_option,
    add_node_bus_options,
    add_scenario_options,
    add_serve_options,
    check_transmit,
    node_bus_kwargs,
    say_stderr,
    scenario_from_args,
)
from hil.runners.interrupt import Interrupted, handle_signals, interrupted_line
from hil.runners.processes import ServeTimeouts, serve_firmware
from hil.scenario import make_firmware, prepare_run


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
    add_clock_option(parser)
    parser.set_defaults(func=_do_firmware)


def _do_firmware(args: argparse.Namespace) -> int:
    check_transmit(args.interface, args.allow_transmit)
    scenario = scenario_from_args(args)
    setup = prepare_run(scenario, None, None)
    bus = open_node_bus("FW", setup.codec, args.interface, args.channel, args.bitrate,
                        **node_bus_kwargs(args))
    try:
        firmware = make_firmware(scenario, setup.params, setup.network, setup.codec, bus)
        with handle_signals(polled=False):
            try:
                return _serve(args, scenario.clock, firmware, bus)
            except Interrupted as err:
                braked = firmware.brake_for_exit()
                print(interrupted_line(
                    "inpipe firmware", err.signum,
                    f"{'sent BRAKE, ' if braked else ''}state {firmware.state.value}, fault "
                    f"{firmware.fault.value}, {firmware.steps} steps"), file=sys.stderr,
                    flush=True)
                return err.exit_status
    finally:
        bus.shutdown()


def _serve(args: argparse.Namespace, clock: str, firmware: Firmware, bus: can.BusABC) -> int:
    print(f"inpipe firmware: listening on "
          f"{describe_bus(bus, args.interface, args.channel)}", file=sys.stderr, flush=True)
    if clock == "wall":
        from hil.runners.wallclock import serve_firmware_wall

        return serve_firmware_wall(firmware, bus, start_s=args.start_timeout,
                                   idle_s=args.idle_timeout,
                                   say=say_stderr("inpipe firmware"))
    return serve_firmware(firmware, bus, timeouts=ServeTimeouts(args.start_timeout,
                                                                args.idle_timeout))
