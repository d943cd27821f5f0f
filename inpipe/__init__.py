"""Shared foundation of the inpipe packages: the project's exception tree."""

from inpipe.errors import (
    ConfigError,
    FrameError,
    InpipeError,
    NetworkFileError,
    ProtocolError,
    WaitTimeoutError,
)

__all__ = [
    "ConfigError",
    "FrameError",
    "InpipeError",
    "NetworkFileError",
    "ProtocolError",
    "WaitTimeoutError",
]
