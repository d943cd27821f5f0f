"""Fixtures for tests that need a real SocketCAN ``vcan0``.

They skip, with the reason, wherever there is no AF_CAN or no vcan0 (e.g. this project's
development machines, whose kernel has no CAN).  Run them for real with ``.ci/socketcan``
(inside a small VM) or on a Linux box with ``modprobe vcan`` and vcan0 up.
"""

from __future__ import annotations

import functools
import shutil
from collections.abc import Iterator

import can
import pytest

CHANNEL = "vcan0"


@functools.cache
def vcan_unavailable_reason(channel: str = CHANNEL) -> str | None:
    """``None`` if a python-can socketcan bus opens on *channel*, else why not."""
    try:
        bus = can.Bus(interface="socketcan", channel=channel)
    except (OSError, can.CanError, ImportError, ValueError) as exc:
        return f"no SocketCAN {channel} on this host ({type(exc).__name__}: {exc})"
    bus.shutdown()
    return None


def require_vcan(channel: str = CHANNEL) -> None:
    """Skip the calling test unless *channel* is usable."""
    reason = vcan_unavailable_reason(channel)
    if reason is not None:
        pytest.skip(reason)


def require_tool(name: str) -> str:
    """Skip unless the can-utils program *name* is installed; return its path."""
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"{name} not installed (apt-get install can-utils)")
    return path


@pytest.fixture
def vcan_channel() -> str:
    """The name of a usable vcan channel; skips the test if there is none."""
    require_vcan(CHANNEL)
    return CHANNEL


@pytest.fixture
def candump() -> str:
    """Path of can-utils' ``candump``; skips the test if it is not installed."""
    return require_tool("candump")


@pytest.fixture
def cansend() -> str:
    """Path of can-utils' ``cansend``; skips the test if it is not installed."""
    return require_tool("cansend")


@pytest.fixture
def vcan_bus(vcan_channel: str) -> Iterator[can.BusABC]:
    """A python-can socketcan bus on vcan0, shut down after the test."""
    bus = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        yield bus
    finally:
        bus.shutdown()
