"""The ``inpipe`` command line: one module per command, each with ``add_subparser``."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from collections.abc import Sequence
from importlib import import_module, metadata
from typing import NoReturn

from hil.runners.interrupt import exit_status, interrupted_line
from inpipe.errors import InpipeError

#: Command modules under hil.cli, in the order ``inpipe --help`` lists them.
COMMANDS = ("run", "plant", "firmware", "host", "operate", "vm", "replay", "decode", "monitor",
            "faults", "sweep", "export_fmu")


class OneLineParser(argparse.ArgumentParser):
    """argparse with a single-line error (no usage block), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def package_version() -> str:
    """The installed distribution's version (its metadata, as pip shows it)."""
    try:
        return metadata.version("inpipe")
    except metadata.PackageNotFoundError:
        return "(not installed: no package metadata)"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="inpipe",
        description="Hardware-in-the-loop toolkit for a three-track in-pipe robot with a "
                    "passive three-output differential.")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    parser.add_argument("--version", action="version", version=f"inpipe {package_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True,
                                       parser_class=OneLineParser)
    for name in COMMANDS:
        try:
            module = import_module(f"hil.cli.{name}")
        except ModuleNotFoundError as err:
            if err.name == f"hil.cli.{name}":
                continue
            raise
        module.add_subparser(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        _quiet_stdout()  # the reader went away (``inpipe decode run.log | head``): done
        return 0
    except InpipeError as err:
        print(f"inpipe {args.command}: error: {err}", file=sys.stderr)
        return 1
    except OSError as err:
        where = f"{err.filename}: " if err.filename else ""
        print(f"inpipe {args.command}: error: {where}{err.strerror or err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as err:  # before a command's own handling, or a second signal
        signum = getattr(err, "signum", signal.SIGINT)
        print(interrupted_line(f"inpipe {args.command}", signum, "stopped"), file=sys.stderr)
        return exit_status(signum)


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's final flush does not fail
    on the closed pipe again."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout without a file descriptor (tests)
        pass
    finally:
        os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
