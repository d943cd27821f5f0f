"""``vm`` subcommand: run a command inside a small VM with a real vcan0."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from devtools import vcan_vm


def _do_vm(args: argparse.Namespace) -> int:
    command: list[str] = list(args.command)
    if command[:1] == ["--"]:
        command = command[1:]
    if not command:
        sys.stderr.write("inpipe vm: error: no command given (usage: inpipe vm [...] -- CMD)\n")
        return 2
    outdir: Path = (
        args.outdir if args.outdir is not None else Path(tempfile.mkdtemp(prefix="inpipe-vm-"))
    )
    try:
        result = vcan_vm.run_in_vm(command, outdir, timeout_s=args.timeout,
                                   memory=args.memory, cpus=args.cpus)
    except vcan_vm.VmError as exc:
        sys.stderr.write(f"inpipe vm: error: {exc}\n")
        return vcan_vm.EXIT_VM_ERROR
    except OSError as exc:
        sys.stderr.write(f"inpipe vm: error: {exc}\n")
        return vcan_vm.EXIT_VM_ERROR
    vcan_vm.copy_file_to(result.stdout_path, sys.stdout)
    vcan_vm.copy_file_to(result.stderr_path, sys.stderr)
    reason = vcan_vm.describe_failure(result)
    if reason is not None:
        sys.stderr.write(f"inpipe vm: error: {reason}\n")
    return vcan_vm.exit_code(result)


def add_subparser(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    parser = subparsers.add_parser(
        "vm",
        description="Run a command inside a small VM with a real vcan0.",
        help="run a command inside a small VM with a real vcan0",
    )
    parser.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        metavar="SECONDS",
        help="wall timeout for the whole run, boot included (default: %(default)s)",
    )
    parser.add_argument(
        "--outdir",
        type=Path,
        default=None,
        metavar="DIR",
        help="where the guest writes its output (default: a fresh temp dir)",
    )
    vcan_vm.add_vm_options(parser)
    parser.add_argument("command", nargs=argparse.REMAINDER, help="the command to run, after '--'")
    parser.set_defaults(func=_do_vm)
