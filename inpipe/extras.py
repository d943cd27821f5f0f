"""The command that installs one of the package's extras (pyproject.toml), for the hint
in an error: pip run by the interpreter that runs inpipe, so that it works the same from
a checkout's venv (an editable install) and from an installed wheel; pip finds inpipe
installed and adds only what the extra needs."""

from __future__ import annotations

import shlex
import sys


def install_hint(extra: str) -> str:
    """``/path/to/python -m pip install 'inpipe[EXTRA]'``."""
    return f"{shlex.quote(sys.executable)} -m pip install 'inpipe[{extra}]'"
