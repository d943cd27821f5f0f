"""The firmware's only ways to the world: a frame bus and a clock.

Any ``can.BusABC`` (python-can) satisfies :class:`BusPort`; hil/ supplies the clock.
In lockstep the clock is the plant's SYNC frame, so the firmware is given none.
"""

from __future__ import annotations

from typing import Protocol

import can


class BusPort(Protocol):
    """Send and receive CAN frames (the subset of ``can.BusABC`` the firmware uses)."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None: ...

    def recv(self, timeout: float | None = None) -> can.Message | None: ...


class Clock(Protocol):
    """Monotonic time in seconds."""

    def now(self) -> float: ...
