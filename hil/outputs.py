"""Output files that appear whole or not at all, with ordinary permissions.

Every file a command writes (log, JSON report) is written to a temporary file beside its
target and moved over the target only when complete, so a failed run never deletes or
truncates an existing file; the result gets the mode a plain ``open(path, "w")`` would
(0666 less the umask), not ``mkstemp``'s 0600.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from inpipe.errors import ConfigError


def folder_of(path: Path) -> Path:
    return path.parent if str(path.parent) else Path(".")


def check_writable(path: Path, what: str = "output") -> None:
    """A one-line :class:`ConfigError` now for a target that cannot be written later."""
    folder = folder_of(path)
    if not folder.is_dir():
        raise ConfigError(f"{path}: folder {folder} does not exist")
    if path.is_dir():
        raise ConfigError(f"{path}: cannot write {what}: it is a folder")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ConfigError(f"{path}: cannot write {what}: not writable")


def default_mode() -> int:
    """0666 less the process umask."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


class AtomicFile:
    """A temporary file beside ``path`` (same suffixes, so writers that pick their format
    by suffix see the right one); :meth:`commit` moves it over ``path``, :meth:`discard`
    removes it."""

    def __init__(self, path: Path, what: str = "output") -> None:
        check_writable(path, what)
        suffix = "".join(path.suffixes[-2:])
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix,
                                       dir=folder_of(path))
        except OSError as err:
            raise ConfigError(f"{path}: cannot write {what}: {err.strerror}") from None
        os.close(fd)
        self.path = path
        self.tmp = Path(tmp)
        self.done = False

    def commit(self) -> None:
        if self.done:
            return
        self.done = True
        os.chmod(self.tmp, default_mode())
        os.replace(self.tmp, self.path)

    def discard(self) -> None:
        if self.done:
            return
        self.done = True
        self.tmp.unlink(missing_ok=True)


def write_text_atomic(path: Path, text: str, what: str = "output") -> None:
    """``path.write_text(text)``, whole or not at all."""
    out = AtomicFile(path, what)
    try:
        out.tmp.write_text(text, encoding="utf-8")
    except BaseException:
        out.discard()
        raise
    out.commit()
