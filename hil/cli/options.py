"""Argument types and options shared by several commands."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from hil.buses import DEFAULT_INTERFACE
from hil.scenario import CLOCKS
from sim_plant import DIFFERENTIALS


def angle_deg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an angle in degrees: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite angle: {text!r}")
    return value


def int_at_least(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer {what}: {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"{what} must be >= {low}, got {value}")
    return value


def bitrate(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a bit rate in bit/s: {text!r}") from None
    if not 0 < value <= 1_000_000:
        raise argparse.ArgumentTypeError(f"a classic CAN bit rate is 1..1000000 bit/s, "
                                         f"got {value}")
    return value


def seed(text: str) -> int:
    return int_at_least(text, 0, "seed")


def param(text: str) -> tuple[str, str]:
    name, sep, value = text.partition("=")
    if not sep or not name or not value:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return (name.strip(), value.strip())


def add_scenario_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--network", default="paper", metavar="FILE",
                        help="pipe network TOML file, or a built-in name (default: paper)")
    parser.add_argument("--orientation", type=angle_deg, default=0.0, metavar="DEG",
                        help="roll orientation mu of track A from the bends' inner side "
                             "(default 0)")
    parser.add_argument("--differential", choices=tuple(DIFFERENTIALS),
                        default="three_output", help="drive train (default three_output)")
    parser.add_argument("--seed", type=seed, default=1, help="noise seed (default 1)")
    parser.add_argument("--param", type=param, action="append", default=[],
                        metavar="NAME=VALUE", help="override a robot parameter "
                        "(see sim_plant/params.py); repeatable")


def add_clock_option(parser: argparse.ArgumentParser) -> None:
    """``--clock sim|wall`` of every command that runs a node."""
    parser.add_argument("--clock", choices=CLOCKS, default="sim",
                        help="sim: lockstep, the plant's SIM_Sync is the clock (default); "
                             "wall: every node runs free on its own wall clock")


def node_bus_kwargs(args: argparse.Namespace) -> dict[str, bool]:
    """python-can options of a node's bus: on the wall clock a virtual bus stamps frames
    when they are sent (their arrival), where lockstep keeps the sender's stamps."""
    kwargs = {"receive_own_messages": False}
    if getattr(args, "clock", "sim") == "wall" and args.interface == "virtual":
        kwargs["preserve_timestamps"] = False
    return kwargs


def add_odometer_option(parser: argparse.ArgumentParser) -> None:
    """``--no-odometer`` of the commands that run the plant (run, plant)."""
    parser.add_argument("--no-odometer", action="store_true",
                        help="run without the odometer (idler) wheel: the estimator must then "
                             "report common-mode slip as not observable")


def add_map_option(parser: argparse.ArgumentParser) -> None:
    """``--no-map`` of the commands that configure the firmware (run, replay, firmware)."""
    parser.add_argument("--no-map", action="store_true",
                        help="do not give the firmware the pipe map: no map-matched "
                             "localisation, the distance is dead reckoning only")


def add_bus_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--interface", default=DEFAULT_INTERFACE,
                        help="python-can interface (default virtual)")
    parser.add_argument("--channel", default=None,
                        help="python-can channel (default: a fresh virtual channel)")
    parser.add_argument("--bitrate", type=bitrate, default=500_000,
                        help="bit rate in bit/s, for interfaces that set it (default 500000)")


def output_path(text: str) -> Path:
    return Path(text)


def add_node_bus_options(parser: argparse.ArgumentParser) -> None:
    """Bus options of a node in its own process: unset ones fall back on python-can's
    own configuration (``~/.canrc``, ``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_BITRATE``)."""
    parser.add_argument("--interface", default=None,
                        help="python-can interface, e.g. socketcan (default: python-can's "
                             "configuration)")
    parser.add_argument("--channel", default=None,
                        help="python-can channel, e.g. vcan0 (default: python-can's "
                             "configuration)")
    parser.add_argument("--bitrate", type=bitrate, default=None,
                        help="bit rate in bit/s, for interfaces that set it "
                             "(default: python-can's configuration)")
    parser.add_argument("--allow-transmit", action="store_true",
                        help="allow transmitting on a non-virtual interface (a real bus)")


def positive_seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be > 0 seconds, got {text!r}")
    return value


def add_serve_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--start-timeout", type=positive_seconds, default=30.0,
                        metavar="S", help="give up if no SIM_Sync arrives within S wall "
                        "seconds (default 30)")
    parser.add_argument("--idle-timeout", type=positive_seconds, default=1.0, metavar="S",
                        help="end once SIM_Sync has been silent for S wall seconds "
                             "(default 1); the firmware's SYNC watchdog uses the same "
                             "limit")
