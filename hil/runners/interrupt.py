"""SIGINT and SIGTERM: a command stops cleanly and keeps what it recorded.

A command that runs (``inpipe run``, ``plant``, ``firmware``, ``host``, ``faults``,
``sweep``) wraps its work in :func:`handle_signals`. What happens on the signal:

- ``polled`` (the nodes that record: a run, the plant, a campaign): the first SIGINT or
  SIGTERM only sets :class:`StopRequest`; the runner's loop asks it once a cycle and ends
  the run with outcome ``interrupted`` at a cycle boundary, so the log, the report and the
  JSON are those of a run that ended there. A second signal raises :class:`Interrupted`
  at once (an impatient operator, or a loop stuck in a wait).
- not polled (the firmware and the host, which record nothing): the first signal raises
  :class:`Interrupted` where the node is; the command catches it, brakes (the firmware)
  and exits.

Either way the command ends with one line on stderr (:func:`interrupted_line`) and the
exit status a shell gives a process ended by that signal: 128 + signal number (130 for
SIGINT, 143 for SIGTERM). Design: docs/interrupted-runs.md.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

#: The signals a command stops on.
SIGNALS = (signal.SIGINT, signal.SIGTERM)


def exit_status(signum: int) -> int:
    """A shell's exit status of a process ended by ``signum`` (130 SIGINT, 143 SIGTERM)."""
    return 128 + signum


def signal_name(signum: int) -> str:
    return signal.Signals(signum).name


class Interrupted(KeyboardInterrupt):
    """Raised by the handler (see the module docstring); carries the signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal_name(signum))
        self.signum = signum

    @property
    def exit_status(self) -> int:
        return exit_status(self.signum)


class StopRequest:
    """The first SIGINT/SIGTERM a command got (None: none yet); true once it came, so a
    runner can take it as its ``stop()``."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self) -> bool:
        return self.signum is not None

    @property
    def exit_status(self) -> int:
        if self.signum is None:
            raise ValueError("no signal received")
        return exit_status(self.signum)


@contextmanager
def handle_signals(*, polled: bool = True) -> Iterator[StopRequest]:
    """SIGINT and SIGTERM handled for the block (see the module docstring); the previous
    handlers come back after it. Outside the main thread (where Python delivers no
    signal) nothing is installed and the request never comes."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        first = request.signum is None
        if first:
            request.signum = signum
        if not polled or not first:
            raise Interrupted(signum)

    before = {s: signal.signal(s, handler) for s in SIGNALS}
    try:
        yield request
    finally:
        for s, old in before.items():
            signal.signal(s, old)


def interrupted_line(prog: str, signum: int, what: str) -> str:
    """The command's one stderr line: ``inpipe run: interrupted (SIGTERM): ...``."""
    return f"{prog}: interrupted ({signal_name(signum)}): {what}"
