"""Opening python-can buses for the nodes of a run."""

from __future__ import annotations

import itertools
from typing import Any

import can

from inpipe.errors import ConfigError

DEFAULT_INTERFACE = "virtual"
_run_ids = itertools.count(1)


def fresh_virtual_channel() -> str:
    """A virtual channel name no other run in this process uses."""
    return f"inpipe-{next(_run_ids)}"


def open_bus(interface: str | None, channel: str | None, bitrate: int | None = None,
             **kwargs: Any) -> can.BusABC:
    """``can.Bus`` with a one-line :class:`ConfigError` instead of a traceback.

    ``interface`` or ``channel`` None fall back on python-can's own configuration
    (``~/.canrc``, ``CAN_INTERFACE``, ``CAN_CHANNEL``...).
    """
    config: dict[str, Any] = dict(kwargs)
    if interface is not None:
        config["interface"] = interface
    if channel is not None:
        config["channel"] = channel
    if bitrate is not None and interface not in ("virtual", "socketcan"):
        config["bitrate"] = bitrate
    if interface == "virtual":
        config.setdefault("preserve_timestamps", True)
    try:
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as err:
        where = f"{interface or '(python-can config)'} {channel or ''}".strip()
        raise ConfigError(f"cannot open CAN bus {where}: {err}") from None


def describe_bus(bus: can.BusABC, interface: str | None, channel: str | None) -> str:
    """What a node says it listens on: python-can's ``channel_info`` where the interface
    sets one (most leave python-can's "unknown"), else interface and channel."""
    info = str(getattr(bus, "channel_info", "") or "")
    if info and info != "unknown":
        return info
    name = interface or type(bus).__name__
    where = channel if channel is not None else getattr(bus, "channel", None)
    return f"{name} channel {where}" if where not in (None, "") else f"{name} (default channel)"
