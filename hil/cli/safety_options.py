"""Options of the commands that put frames on a bus: fault injection and the transmit
guard (a non-virtual interface is a real bus: transmitting needs ``--allow-transmit``)."""

from __future__ import annotations

import argparse
import dataclasses

from dbc import load_codec
from hil.faults.plan import BUILTIN_PLANS, load_plan
from hil.scenario import Scenario
from inpipe.errors import ConfigError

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
