"""What several commands share: argument types, option groups, the transmit guard, the
scenario from the options, the output checks and the JSON writer."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dbc import load_codec
from hil.analysis.logfiles import log_format
from hil.buses import DEFAULT_INTERFACE
from hil.faults.plan import BUILTIN_PLANS, load_plan
from hil.mission import load_mission
from hil.outputs import check_writable, write_text_atomic
from hil.runners.interrupt import StopRequest, handle_signals, interrupted_line
from hil.scenario import CLOCKS, Scenario
from inpipe.errors import ConfigError
from sim_plant import DIFFERENTIALS, PAPER_ROBOT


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


def add_mission_option(parser: argparse.ArgumentParser) -> None:
    """``--mission FILE`` of the commands that run a host (run, host)."""
    parser.add_argument("--mission", metavar="FILE", default=None,
                        help="drive the steps of a mission TOML file ([[step]] tables with "
                             "goto = MM, wait_s = S, speed = MM_S or back_out = true; "
                             "docs/operator.md) instead of one traverse")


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
    parser.add_argument("--bitrate", type=bitrate, default=None,
                        help="bit rate in bit/s, for interfaces that set it (default: the "
                             "DBC's Baudrate)")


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


#: Interfaces on which transmitting cannot reach real hardware.
SAFE_INTERFACES = ("virtual",)


def add_safety_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--faults", metavar="FILE|NAME", default=None,
                        help="inject the faults of a plan TOML file or a built-in plan "
                             f"({', '.join(BUILTIN_PLANS)})")
    parser.add_argument("--allow-transmit", action="store_true",
                        help="allow transmitting on a non-virtual interface")


def check_transmit(interface: str | None, allowed: bool) -> None:
    if interface not in SAFE_INTERFACES and not allowed:
        raise ConfigError(f"interface {interface or '(python-can config)'} may reach real "
                          "hardware: pass --allow-transmit to transmit on it")


def apply_safety_options(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    """Check the transmit guard and load the fault plan, before anything is opened."""
    check_transmit(args.interface, args.allow_transmit)
    if args.faults is None:
        return scenario
    return dataclasses.replace(scenario, faults=load_plan(args.faults, load_codec()))


def write_json_atomic(path: Path, data: Any, schema: str) -> None:
    """The JSON file, whole or not at all, mode 0666 less the umask (as the logs);
    ``schema`` names its JSON Schema (hil/schemas/SCHEMA.schema.json), against which it
    is checked first under ``INPIPE_CHECK_SCHEMAS=1`` (hil.analysis.schema)."""
    from hil.analysis.schema import check

    check(schema, data)
    write_text_atomic(path, json.dumps(data, indent=2) + "\n", "JSON report")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The scenario of :func:`add_scenario_options`'s options (and
    :func:`add_odometer_option`'s where the command has it)."""
    params = PAPER_ROBOT.with_overrides(dict(args.param)) if args.param else PAPER_ROBOT
    return Scenario(network=args.network, orientation_deg=args.orientation,
                    differential=args.differential, seed=args.seed, params=params,
                    odometer=not getattr(args, "no_odometer", False),
                    clock=getattr(args, "clock", "sim"),
                    robot_frames_only=getattr(args, "robot_frames_only", False),
                    map_matching=not getattr(args, "no_map", False),
                    mission=None if getattr(args, "mission", None) is None else
                    load_mission(args.mission))


def check_outputs(args: argparse.Namespace) -> None:
    """Every output path of the command checked before any work: folder, not a folder
    itself, writable; the log's format known; the plot's suffix one matplotlib writes."""
    plot = getattr(args, "plot", None)
    for path, what in ((args.log, "log"), (args.json, "JSON report"), (plot, "plot")):
        if path is not None:
            check_writable(path, what)
    if args.log is not None:
        log_format(args.log)
    if plot is not None and plot.suffix.lower() not in (".png", ".svg", ".pdf"):
        raise ConfigError(f"{plot}: plot suffix must be .png, .svg or .pdf")


def interruptible(args: argparse.Namespace, prog: str,
                  body: Callable[[argparse.Namespace, StopRequest], int]) -> int:
    """``body(args, stop)`` of a command that records, with SIGINT/SIGTERM setting
    ``stop`` (hil.runners.interrupt): the runner then ends the run as ``interrupted``,
    the command writes its outputs of what was recorded, and this adds the one stderr
    line and returns the exit status 128 + signal."""
    with handle_signals() as stop:
        status = body(args, stop)
        if stop.signum is None:
            return status
        written = [str(p) for p in (getattr(args, "log", None), getattr(args, "json", None))
                   if p is not None]
        what = f"wrote {' and '.join(written)}" if written else "stopped"
        print(interrupted_line(prog, stop.signum, f"{what} (outcome interrupted)"),
              file=sys.stderr, flush=True)
        return stop.exit_status


def say_stderr(prog: str) -> Callable[[str], None]:
    def say(text: str) -> None:
        print(f"{prog}: {text}", file=sys.stderr, flush=True)
    return say
