"""``inpipe`` commands as separate processes forked from the test process, which has
imported the project once.

In the emulated guest an interpreter start and the project's imports (numpy, cantools,
python-can, and scipy.stats through filterpy in the firmware) take 30-60 s of guest time
per process, most of a short test. A forked child runs ``hil.cli.main(argv)``, as
``python -m hil.cli`` does, in a process of its own with its own sockets: what the
tests check (nodes talking only over vcan0) is the same, only the start is saved. The
interpreter start itself is tested on the host (tests/test_multicast.py starts real
``python -m hil.cli`` processes).

:class:`ForkedCommand` has the parts of :class:`subprocess.Popen` the tests use.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Sequence
from typing import BinaryIO, NoReturn

import hil.cli

_preloaded = False


def preload() -> None:
    """Import every command module, and what the firmware imports when it builds its
    estimator, once, before the first fork (not at import: on a host without vcan0 the
    tests that fork skip)."""
    global _preloaded
    if not _preloaded:
        hil.cli.build_parser()
        import filterpy.kalman  # noqa: F401

        _preloaded = True


def _child(argv: Sequence[str], stdin_fd: int, stdout_fd: int, stderr_fd: int) -> NoReturn:
    code = 1
    try:
        os.dup2(stdin_fd, 0)
        os.dup2(stdout_fd, 1)
        os.dup2(stderr_fd, 2)
        # the test process's streams are pytest's captures: the child's are its files
        sys.stdin = open(0, encoding="utf-8", closefd=False)  # noqa: SIM115
        sys.stdout = open(1, "w", encoding="utf-8", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", encoding="utf-8", buffering=1, closefd=False)  # noqa: SIM115
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        logging.root.handlers.clear()  # pytest's; hil.cli.main sets up its own
        code = hil.cli.main(list(argv))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)


class ForkedCommand:
    """``inpipe ARGV`` in a forked child, stdout and stderr to the given files, stdin a
    pipe (``stdin=True``) or /dev/null."""

    def __init__(self, argv: Sequence[str], stdout: BinaryIO, stderr: BinaryIO,
                 stdin: bool = False) -> None:
        preload()
        if stdin:
            read_fd, write_fd = os.pipe()
        else:
            read_fd, write_fd = os.open(os.devnull, os.O_RDONLY), -1
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        pid = os.fork()
        if pid == 0:
            if write_fd >= 0:
                os.close(write_fd)
            _child(argv, read_fd, stdout.fileno(), stderr.fileno())
        os.close(read_fd)
        self.pid = pid
        self.args = list(argv)
        self.returncode: int | None = None
        self.stdin: BinaryIO | None = os.fdopen(write_fd, "wb", buffering=0) \
            if write_fd >= 0 else None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(0.05)
        assert self.returncode is not None
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            os.kill(self.pid, sig)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)
