"""One exception tree for the whole project.

``InpipeError`` is the root; subclasses name the phase that failed. The CLI catches
``InpipeError`` (and ``OSError``) and prints a single line. Bad arguments to a function
stay plain ``ValueError``.
"""


class InpipeError(Exception):
    """Root of every error the project raises on purpose."""


class ConfigError(InpipeError):
    """A configuration input (parameters, DBC path, fault plan, CLI option) is invalid."""


class NetworkFileError(ConfigError):
    """A pipe-network TOML file is invalid; the message names file, segment and field."""


class ProtocolError(InpipeError):
    """Something on the bus does not follow the wire format."""


class FrameError(ProtocolError):
    """A frame cannot be decoded: unknown ID, wrong length, or failed end-to-end check."""


class WaitTimeoutError(InpipeError):
    """A node or the lockstep barrier waited longer than its timeout."""
