"""Run a command inside a small virtme-ng (QEMU) VM that has a real SocketCAN ``vcan0``.

The development and CI machines run a kernel without CAN, so ``vcan0`` cannot exist on
the host.  virtme-ng boots the distribution's stock kernel (which has ``vcan`` as a
module) in QEMU over a read-only view of the host's root filesystem; the guest thus sees
the host's Python, virtual environments, checkout and can-utils.

Things this module relies on (measured, see ``can-on-this-machine.md``):

* ``--disable-kvm`` is required: a KVM guest hangs right after the boot loader here.
* The guest's stdout is unreliable (lines before power-off get lost), so everything the
  guest produces -- a boot marker, the command's stdout/stderr and its exit status -- is
  written to files in the ``--rwdir`` output directory and read back on the host.
* The guest root filesystem is read-only apart from overlay folders and ``--rwdir``.
* The 9p root is slow for Python: every file lookup is a round trip through the emulated
  virtio device, and an interpreter start makes hundreds (``python -c pass`` took 15 s
  in a guest on a loaded host; ``import numpy`` 18-51 s). With ``--pack`` (``.ci/socketcan``
  packs the checkout, the virtual environment and the standard library) each folder is
  packed on the host into an ext4 image, attached over virtio-blk and mounted read-only
  at the same path in the guest, so lookups and reads stay in the guest's own page cache.

Usage as a script (used by ``.ci/socketcan``)::

    python -m devtools.vcan_vm --outdir DIR --timeout 600 -- python -u -m pytest -m socketcan
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, BinaryIO, TextIO

__all__ = [
    "BOOTED_MARKER",
    "RETURNCODE_FILE",
    "STDERR_FILE",
    "STDOUT_FILE",
    "VCAN_MARKER",
    "VmError",
    "VmResult",
    "add_vm_options",
    "build_exec_string",
    "build_vng_command",
    "copy_file_to",
    "describe_failure",
    "exit_code",
    "find_kernel",
    "find_vng",
    "main",
    "pack_folders",
    "python_folders",
    "run_in_vm",
]

log = logging.getLogger(__name__)

#: Files the guest writes into the output directory.
BOOTED_MARKER = "guest-booted"
VCAN_MARKER = "guest-vcan-up"
RETURNCODE_FILE = "guest-returncode"
STDOUT_FILE = "guest-stdout.txt"
STDERR_FILE = "guest-stderr.txt"
#: Files the host writes into the output directory.
COMMAND_SCRIPT = "guest-command.sh"
VNG_LOG = "vng-console.log"

#: Exit codes of ``python -m devtools.vcan_vm`` when the guest command did not report one.
EXIT_VM_ERROR = 2  # vng / kernel missing, bad arguments
EXIT_NOT_BOOTED = 90  # the VM did not start (twice)
EXIT_NO_RESULT = 91  # the VM started but no exit status came back (timeout, crash)
EXIT_VCAN_FAILED = 92  # the VM started but vcan0 could not be set up

_DEFAULT_BOOT_TIMEOUT_S = 180.0
#: Guest memory. vng's own default (1 GiB) is tight for three Python nodes with numpy
#: and scipy plus pytest; page reclaim over the 9p root then stalls them.
DEFAULT_MEMORY = "2G"
#: Default and maximum socket receive buffer in the guest, bytes. The stock 208 KiB
#: holds 278 CAN frames (measured in the guest); the TCG guest can stall a process for
#: seconds when the host is busy, and a node that falls behind by more than its buffer
#: loses frames. 8 MiB holds about 11,000, a minute of this project's bus traffic.
GUEST_RMEM_BYTES = 8 * 1024 * 1024
#: Guest-side record of which packed folders were mounted (one line each).
IMAGES_FILE = "guest-images.txt"
#: Folders never copied into an image (caches the guest does not read).
_PACK_SKIP = frozenset({".git", ".mypy_cache", ".ruff_cache", ".pytest_cache", ".hypothesis"})
_KILL_GRACE_S = 5.0
_POLL_S = 0.25


class VmError(Exception):
    """The VM cannot be run at all (vng or kernel missing, bad output directory...)."""


@dataclass(frozen=True)
class VmResult:
    """Outcome of :func:`run_in_vm`.

    ``returncode`` is the exit status of the command inside the guest, read from a file
    the guest wrote; it is ``None`` when no status came back (VM did not boot, vcan0
    setup failed, wall timeout, guest crash).
    """

    booted: bool
    vcan_up: bool
    returncode: int | None
    timed_out: bool
    wall_time_s: float
    boot_time_s: float | None
    attempts: int
    vng_returncode: int | None
    outdir: Path
    stdout_path: Path
    stderr_path: Path
    console_log_path: Path
    command: tuple[str, ...]
    #: Folders packed into images for the guest, and the seconds the packing took.
    packed: tuple[Path, ...] = ()
    pack_time_s: float | None = None

    @property
    def ok(self) -> bool:
        """True if the guest command ran and exited with status 0."""
        return self.returncode == 0


def _version_key(text: str) -> tuple[tuple[int, int | str], ...]:
    parts = re.split(r"[.\-+~]", text)
    return tuple((0, int(p)) if p.isdigit() else (1, p) for p in parts)


def find_kernel(boot_dir: Path = Path("/boot")) -> Path:
    """Return the newest readable ``vmlinuz-*`` in *boot_dir*.

    Prefers kernels whose modules are installed (``/lib/modules/<version>``), since the
    guest must ``modprobe vcan``.
    """
    images = sorted(
        (p for p in boot_dir.glob("vmlinuz-*") if p.is_file()),
        key=lambda p: _version_key(p.name.removeprefix("vmlinuz-")),
        reverse=True,
    )
    if not images:
        raise VmError(
            f"no kernel image {boot_dir}/vmlinuz-* found "
            "(install one, e.g. 'apt-get install -y linux-image-amd64')"
        )
    with_modules = [
        p for p in images if Path("/lib/modules", p.name.removeprefix("vmlinuz-")).is_dir()
    ]
    chosen = with_modules[0] if with_modules else images[0]
    if not with_modules:
        log.warning("no /lib/modules for %s; 'modprobe vcan' will probably fail", chosen)
    if not os.access(chosen, os.R_OK):
        raise VmError(f"kernel image {chosen} is not readable (run as root?)")
    log.debug("kernel image: %s", chosen)
    return chosen


def find_vng() -> Path:
    """Return the ``vng`` executable: on ``PATH`` or next to the running Python."""
    candidates: list[Path] = []
    on_path = shutil.which("vng")
    if on_path:
        candidates.append(Path(on_path))
    candidates.append(Path(sys.executable).parent / "vng")
    for cand in candidates:
        if cand.is_file() and os.access(cand, os.X_OK):
            return cand
    raise VmError(
        "virtme-ng ('vng') not found on PATH or next to "
        f"{sys.executable} (install it with 'pip install virtme-ng')"
    )


def python_folders(python: Path, cwd: Path) -> list[Path]:
    """The folders a guest run of *python* in *cwd* reads its code from: *cwd* (the
    checkout), the virtual environment (``sys.prefix``) and the standard library,
    without the ones inside another."""
    done = subprocess.run(
        [str(python), "-c", "import sys, sysconfig; print(sys.prefix); "
         "print(sysconfig.get_path('stdlib'))"],
        capture_output=True, text=True, timeout=60, check=False)
    if done.returncode != 0:
        raise VmError(f"cannot ask {python} for its folders: {done.stderr.strip()}")
    found = [cwd.resolve(), *(Path(line).resolve() for line in done.stdout.split())]
    return _outermost(found)


def _outermost(folders: Sequence[Path]) -> list[Path]:
    kept: list[Path] = []
    for folder in sorted(set(folders), key=lambda p: len(p.parts)):
        if not any(folder.is_relative_to(k) for k in kept):
            kept.append(folder)
    return kept


def _tree_size(folder: Path) -> tuple[int, int]:
    """Bytes (whole 4 KiB blocks) and inodes an ext4 copy of *folder* needs."""
    blocks = inodes = 0
    for top, _, files in os.walk(folder):
        inodes += 1 + len(files)
        blocks += 1
        for name in files:
            with contextlib.suppress(OSError):
                blocks += -(-os.lstat(os.path.join(top, name)).st_size // 4096)
    return blocks * 4096, inodes


def pack_folders(folders: Sequence[Path], image_dir: Path,
                 exclude: Sequence[str] = ()) -> list[tuple[Path, Path]]:
    """An ext4 image of each folder in *image_dir* (``mke2fs -d``: contents, modes and
    times, so ``.pyc`` files stay valid); returns (image, folder) pairs. The caches of
    :data:`_PACK_SKIP` and the names matching the glob patterns *exclude* (at any depth)
    are left out, through a hard-linked copy; in the guest they are then missing, not
    read from 9p."""
    skip = (*_PACK_SKIP, *exclude)
    mkfs = shutil.which("mke2fs") or shutil.which("mkfs.ext4")
    if mkfs is None:
        raise VmError("mke2fs not found (apt-get install e2fsprogs)")
    images: list[tuple[Path, Path]] = []
    for index, folder in enumerate(folders):
        source = folder
        if exclude or any((folder / name).exists() for name in _PACK_SKIP):
            source = image_dir / f"tree{index}"
            shutil.copytree(folder, source, symlinks=True, copy_function=_link_or_copy,
                            ignore=shutil.ignore_patterns(*skip))
        size, inodes = _tree_size(source)
        image = image_dir / f"tree{index}.ext4"
        with image.open("wb") as fh:
            fh.truncate(int(size * 1.2) + 64 * 1024 * 1024)
        done = subprocess.run(
            [mkfs, "-q", "-F", "-t", "ext4", "-O", "^has_journal", "-b", "4096",
             "-N", str(int(inodes * 1.2) + 1024), "-E", "root_owner=0:0", "-d", str(source),
             str(image)], capture_output=True, text=True, timeout=600, check=False)
        if source != folder:
            shutil.rmtree(source, ignore_errors=True)
        if done.returncode != 0:
            raise VmError(f"mke2fs -d {folder} failed: {done.stderr.strip()}")
        images.append((image, folder))
    return images


def _link_or_copy(src: str, dst: str) -> None:
    """A hard link (no copy of the data), else a copy; a file that went away meanwhile
    (a ``.pyc`` being written beside the run) is left out."""
    try:
        os.link(src, dst)
    except FileNotFoundError:
        return
    except OSError:
        with contextlib.suppress(FileNotFoundError):
            shutil.copy2(src, dst)


def _write_command_script(outdir: Path, command: Sequence[str], cwd: Path) -> Path:
    """Write the guest-side command wrapper into *outdir*.

    The command goes into a file rather than onto the kernel command line (which is
    limited to 2 KiB and awkward to quote).
    """
    script = outdir / COMMAND_SCRIPT
    script.write_text(
        "# written by devtools.vcan_vm; run inside the guest\n"
        "export PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1\n"
        f"cd {shlex.quote(str(cwd))} || exit 126\n"
        f"exec {shlex.join(command)}\n",
        encoding="utf-8",
    )
    return script


def build_exec_string(outdir: Path, mounts: Sequence[Path] = ()) -> str:
    """The shell line given to ``vng --exec``.

    It writes the boot marker first (so the host can tell "VM did not start" from
    "vcan failed"), mounts the packed folders (*mounts*: the folder of each disk, in the
    order of the disks; one that does not mount stays on the 9p root, noted in
    :data:`IMAGES_FILE`), raises the socket receive buffers (:data:`GUEST_RMEM_BYTES`),
    sets up vcan0, runs the command script with its output redirected into *outdir* and
    finally writes the command's exit status there.
    """
    q = shlex.quote
    out = str(outdir)
    images = q(out + "/" + IMAGES_FILE)
    mount = "".join(
        f"if mount -t ext4 -o ro /dev/vd{chr(ord('a') + i)} {q(str(folder))}; "
        f"then echo mounted {q(str(folder))}; else echo 9p {q(str(folder))}; fi >>{images}; "
        for i, folder in enumerate(mounts))
    if mounts:
        mount = "modprobe virtio_blk; modprobe ext4; " + mount
    return (
        f"echo booted >{q(out + '/' + BOOTED_MARKER)}; "
        f"{mount}"
        f"echo {GUEST_RMEM_BYTES} >/proc/sys/net/core/rmem_max; "
        f"echo {GUEST_RMEM_BYTES} >/proc/sys/net/core/rmem_default; "
        "modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0 && "
        f"echo up >{q(out + '/' + VCAN_MARKER)} && "
        f"{{ sh {q(out + '/' + COMMAND_SCRIPT)} </dev/null "
        f">{q(out + '/' + STDOUT_FILE)} 2>{q(out + '/' + STDERR_FILE)}; "
        f"echo $? >{q(out + '/' + RETURNCODE_FILE)}; }}; "
        "sync"
    )


def build_vng_command(
    vng: Path,
    kernel: Path,
    outdir: Path,
    *,
    memory: str | None = None,
    cpus: int | None = None,
    disks: Sequence[tuple[Path, Path]] = (),
) -> list[str]:
    """Full ``vng`` argument list for running the command script in *outdir*; *disks*
    are (image, folder) pairs from :func:`pack_folders`."""
    cmd = [
        str(vng),
        "--run",
        str(kernel),
        "--disable-kvm",
        "--user",
        "root",
        "--rwdir",
        str(outdir),
    ]
    if memory is not None:
        cmd += ["--memory", memory]
    if cpus is not None:
        cmd += ["--cpus", str(cpus)]
    for image, _ in disks:
        cmd += ["--disk", str(image)]
    cmd += ["--exec", build_exec_string(outdir, [folder for _, folder in disks])]
    return cmd


def _vng_env(vng: Path) -> dict[str, str]:
    """Environment for vng: its own bin dir first on PATH (vng runs ``virtme-run``)."""
    env = dict(os.environ)
    bindir = str(vng.parent)
    path = env.get("PATH", os.defpath)
    if bindir not in path.split(os.pathsep):
        env["PATH"] = bindir + os.pathsep + path
    return env


def _copy_stream(src: IO[bytes], dst: BinaryIO) -> None:
    fd = src.fileno()
    with contextlib.suppress(OSError, ValueError):
        while chunk := os.read(fd, 65536):
            dst.write(chunk)
            dst.flush()


def _kill_group(proc: subprocess.Popen[bytes]) -> None:
    """Terminate the process group of *proc* (vng, qemu and helpers), then kill it."""
    for sig, grace in ((signal.SIGTERM, _KILL_GRACE_S), (signal.SIGKILL, _KILL_GRACE_S)):
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, sig)
        try:
            proc.wait(timeout=grace)
            return
        except subprocess.TimeoutExpired:
            continue
    log.error("vng process group %d did not die", proc.pid)


def _clear_guest_files(outdir: Path) -> None:
    for name in (BOOTED_MARKER, VCAN_MARKER, RETURNCODE_FILE, STDOUT_FILE, STDERR_FILE,
                 IMAGES_FILE):
        with contextlib.suppress(FileNotFoundError):
            (outdir / name).unlink()


def _read_returncode(outdir: Path) -> int | None:
    try:
        text = (outdir / RETURNCODE_FILE).read_text(encoding="utf-8").strip()
    except FileNotFoundError:
        return None
    try:
        return int(text)
    except ValueError:
        log.error("unreadable guest exit status %r", text)
        return None


@dataclass
class _Attempt:
    booted: bool
    boot_time_s: float | None
    timed_out: bool
    vng_returncode: int | None


def _watch_boot(proc: subprocess.Popen[bytes], outdir: Path, start: float, deadline: float,
                boot_timeout_s: float) -> tuple[float | None, bool]:
    """Wait for the VM to end, noting when its boot marker appears; kill it when it gives
    no sign of life within *boot_timeout_s* or the wall *deadline* passes. Returns the
    boot time (None: no boot seen) and whether the deadline killed it."""
    boot_time: float | None = None
    while True:
        try:
            proc.wait(timeout=_POLL_S)
            return boot_time, False
        except subprocess.TimeoutExpired:
            pass
        now = time.monotonic()
        if boot_time is None and (outdir / BOOTED_MARKER).exists():
            boot_time = now - start
            log.info("VM booted after %.1f s", boot_time)
        if boot_time is None and now - start > boot_timeout_s:
            log.warning("VM gave no sign of life in %.0f s; killing it", boot_timeout_s)
            _kill_group(proc)
            return boot_time, False
        if now > deadline:
            log.error("wall timeout reached; killing the VM")
            _kill_group(proc)
            return boot_time, True


def _run_once(
    argv: list[str], outdir: Path, deadline: float, boot_timeout_s: float, attempt: int
) -> _Attempt:
    _clear_guest_files(outdir)
    console = outdir / VNG_LOG
    start = time.monotonic()
    log.info("booting VM (attempt %d): %s", attempt, shlex.join(argv))
    with console.open("ab") as con:
        con.write(f"=== attempt {attempt}: {shlex.join(argv)}\n".encode())
        con.flush()
        # vng's output goes through a pipe: QEMU reopens its stdout by path, which
        # would truncate a regular file given to it directly.
        proc = subprocess.Popen(
            argv,
            env=_vng_env(Path(argv[0])),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
        assert proc.stdout is not None
        copier = threading.Thread(
            target=_copy_stream, args=(proc.stdout, con), name="vng-console", daemon=True
        )
        copier.start()
        try:
            boot_time, timed_out = _watch_boot(proc, outdir, start, deadline, boot_timeout_s)
        finally:
            if proc.poll() is None:  # e.g. KeyboardInterrupt
                _kill_group(proc)
            # Leftovers of the group (QEMU helpers) would keep the pipe open.
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            copier.join(timeout=_KILL_GRACE_S)
            proc.stdout.close()
    if boot_time is None and (outdir / BOOTED_MARKER).exists():
        boot_time = time.monotonic() - start  # booted and finished within one poll
    return _Attempt(
        booted=boot_time is not None,
        boot_time_s=boot_time,
        timed_out=timed_out,
        vng_returncode=proc.returncode,
    )


def run_in_vm(
    command: Sequence[str],
    outdir: Path | str | None = None,
    *,
    timeout_s: float = 600.0,
    boot_timeout_s: float = _DEFAULT_BOOT_TIMEOUT_S,
    retries: int = 1,
    cwd: Path | str | None = None,
    kernel: Path | None = None,
    vng: Path | None = None,
    memory: str | None = DEFAULT_MEMORY,
    cpus: int | None = None,
    pack: Sequence[Path] = (),
    pack_exclude: Sequence[str] = (),
) -> VmResult:
    """Run *command* inside a VM with ``vcan0`` up; return once it has finished.

    *timeout_s* bounds the whole call (all boot attempts); *boot_timeout_s* bounds the
    wait for the guest's boot marker.  A boot that gives no sign of life is retried
    *retries* times.  *outdir* (created if needed; a fresh temp dir if ``None``) must be
    a host path: the guest writes its output there.  *cwd* is the guest-side working
    directory (default: the current one).  The folders in *pack* are packed into images
    the guest mounts at the same paths (:func:`pack_folders`; a folder holding *outdir*
    is left on 9p, as the guest must write there); names matching *pack_exclude* are
    left out of the images.

    Raises :class:`VmError` if vng or a kernel is missing or *command* is empty.
    """
    if not command:
        raise VmError("no command given")
    if timeout_s <= 0:
        raise VmError(f"timeout must be positive, got {timeout_s}")
    vng_path, kernel_path = _tools(vng, kernel)
    out = _output_dir(outdir)
    work_dir = Path(cwd).resolve() if cwd is not None else Path.cwd()
    _write_command_script(out, command, work_dir)
    folders = _folders_to_pack(pack, out)
    image_dir = Path(tempfile.mkdtemp(prefix="inpipe-vm-images-")) if folders else None
    try:
        return _run_packed(command, out, folders, image_dir, list(pack_exclude), timeout_s,
                           boot_timeout_s, retries, vng_path, kernel_path, memory, cpus)
    finally:
        if image_dir is not None:
            shutil.rmtree(image_dir, ignore_errors=True)


def _tools(vng: Path | None, kernel: Path | None) -> tuple[Path, Path]:
    """The vng executable and the kernel image: the ones given, or found."""
    vng_path = vng if vng is not None else find_vng()
    if not (vng_path.is_file() and os.access(vng_path, os.X_OK)):
        raise VmError(f"vng executable {vng_path} not found")
    if kernel is not None and not kernel.is_file():
        raise VmError(f"kernel image {kernel} not found")
    return vng_path, kernel if kernel is not None else find_kernel()


def _output_dir(outdir: Path | str | None) -> Path:
    """The host folder the guest writes to: *outdir* (created), or a fresh temp dir."""
    if outdir is None:
        return Path(tempfile.mkdtemp(prefix="inpipe-vm-"))
    out = Path(outdir).resolve()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VmError(f"cannot create output directory {out}: {exc}") from exc
    return out


def _folders_to_pack(pack: Sequence[Path], out: Path) -> list[Path]:
    """The outermost folders of *pack*, but for one holding *out* (the guest must write
    there, so it stays on 9p)."""
    folders = [f for f in _outermost([Path(p).resolve() for p in pack])
               if not out.is_relative_to(f)]
    for skipped in sorted(set(Path(p).resolve() for p in pack) - set(folders)):
        if out.is_relative_to(skipped):
            log.warning("not packing %s: the output directory %s is inside it", skipped, out)
    return folders


def _run_packed(command: Sequence[str], out: Path, folders: list[Path], image_dir: Path | None,
                exclude: list[str], timeout_s: float, boot_timeout_s: float, retries: int,
                vng_path: Path, kernel_path: Path, memory: str | None,
                cpus: int | None) -> VmResult:
    pack_start = time.monotonic()
    disks = pack_folders(folders, image_dir, exclude) if image_dir is not None else []
    pack_time = time.monotonic() - pack_start if disks else None
    if disks:
        log.info("packed %s into images in %.1f s", ", ".join(map(str, folders)), pack_time)
    argv = build_vng_command(vng_path, kernel_path, out, memory=memory, cpus=cpus,
                             disks=disks)

    start = time.monotonic()
    deadline = start + timeout_s
    attempt = _Attempt(booted=False, boot_time_s=None, timed_out=False, vng_returncode=None)
    attempts = 0
    for attempts in range(1, retries + 2):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            break
        attempt = _run_once(argv, out, deadline, min(boot_timeout_s, remaining), attempts)
        if attempt.booted or attempt.timed_out:
            break
        log.warning("VM did not start (vng exit %s); see %s", attempt.vng_returncode, out / VNG_LOG)
    wall = time.monotonic() - start
    returncode = _read_returncode(out)
    result = VmResult(
        booted=attempt.booted,
        vcan_up=(out / VCAN_MARKER).exists(),
        returncode=returncode,
        timed_out=attempt.timed_out,
        wall_time_s=wall,
        boot_time_s=attempt.boot_time_s,
        attempts=attempts,
        vng_returncode=attempt.vng_returncode,
        outdir=out,
        stdout_path=out / STDOUT_FILE,
        stderr_path=out / STDERR_FILE,
        console_log_path=out / VNG_LOG,
        command=tuple(command),
        packed=tuple(folders),
        pack_time_s=pack_time,
    )
    log.info(
        "VM finished: booted=%s vcan_up=%s returncode=%s wall=%.1f s",
        result.booted,
        result.vcan_up,
        result.returncode,
        result.wall_time_s,
    )
    return result


def _last_console_line(path: Path) -> str:
    """Last non-empty line vng printed (often its error message), at most 200 chars."""
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        return ""
    for line in reversed(lines):
        text = line.strip()
        if text and not text.startswith("=== attempt"):
            return text[:200]
    return ""


def describe_failure(result: VmResult) -> str | None:
    """One-line reason why no exit status came back, or ``None`` if one did."""
    if result.returncode is not None:
        return None
    if not result.booted:
        last = _last_console_line(result.console_log_path)
        said = f": {last}" if last else ""
        if result.vng_returncode is not None and result.vng_returncode < 0:
            said = ", killed: no sign of life from the guest within the boot timeout"
        return (
            f"VM did not start after {result.attempts} attempt(s) "
            f"(vng exit {result.vng_returncode}{said}); console log: {result.console_log_path}"
        )
    if not result.vcan_up:
        return (
            "VM started but vcan0 could not be set up (modprobe vcan / ip link failed); "
            f"console log: {result.console_log_path}"
        )
    if result.timed_out:
        return f"timed out after {result.wall_time_s:.0f} s; partial output in {result.outdir}"
    return f"VM stopped without reporting an exit status; see {result.console_log_path}"


def exit_code(result: VmResult) -> int:
    """Process exit code summarising *result* (the guest's own status when known)."""
    if result.returncode is not None:
        return result.returncode
    if not result.booted:
        return EXIT_NOT_BOOTED
    if not result.vcan_up:
        return EXIT_VCAN_FAILED
    return EXIT_NO_RESULT


def copy_file_to(path: Path, stream: TextIO, prefix: str = "") -> None:
    """Write the text of *path* (if it exists) to *stream*, each line after *prefix*."""
    with contextlib.suppress(FileNotFoundError):
        text = path.read_text(encoding="utf-8", errors="replace")
        if prefix:
            text = "".join(f"{prefix}{line}\n" for line in text.splitlines())
        stream.write(text)
        stream.flush()


def _memory(text: str) -> str:
    if re.fullmatch(r"[1-9][0-9]*[MG]", text) is None:
        raise argparse.ArgumentTypeError(f"expected a size such as 2G or 1536M, got {text!r}")
    return text


def _cpus(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive whole number, got {text!r}")
    return value


def add_vm_options(parser: argparse.ArgumentParser) -> None:
    """``--memory`` and ``--cpus`` of the guest (``python -m devtools.vcan_vm``, ``inpipe vm``)."""
    parser.add_argument("--memory", type=_memory, default=DEFAULT_MEMORY, metavar="SIZE",
                        help="guest memory, e.g. 2G (default: %(default)s)")
    parser.add_argument("--cpus", type=_cpus, default=None, metavar="N",
                        help="guest CPUs (default: vng's, all of the host's)")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m devtools.vcan_vm --outdir DIR --timeout S -- CMD...``"""
    parser = argparse.ArgumentParser(
        prog="python -m devtools.vcan_vm",
        description="Run a command inside a small VM with a real vcan0.",
    )
    parser.add_argument("--outdir", type=Path, default=None, help="output directory")
    parser.add_argument("--timeout", type=float, default=600.0, help="wall timeout, seconds")
    parser.add_argument(
        "--boot-timeout", type=float, default=_DEFAULT_BOOT_TIMEOUT_S, help="seconds"
    )
    add_vm_options(parser)
    parser.add_argument("--pack", type=Path, action="append", default=[], metavar="DIR",
                        help="pack DIR into an image the guest mounts at the same path "
                             "(repeatable)")
    parser.add_argument("--pack-python", action="store_true",
                        help="pack the working directory, this Python's virtual environment "
                             "and its standard library (what a Python run in the guest reads)")
    parser.add_argument("--pack-exclude", action="append", default=[], metavar="GLOB",
                        help="leave names matching GLOB (at any depth) out of the images: "
                             "packages the guest never imports (repeatable)")
    parser.add_argument("-q", "--quiet", action="store_true", help="do not echo guest output")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- command ...")
    args = parser.parse_args(argv)
    command: list[str] = list(args.command)
    if command[:1] == ["--"]:
        command = command[1:]
    logging.basicConfig(level=logging.INFO, format="vcan_vm: %(message)s", stream=sys.stderr)
    # an outer ``timeout`` (SIGTERM) must not leave QEMU running: unwind, killing vng's group
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        pack: list[Path] = list(args.pack)
        if args.pack_python:
            pack += python_folders(Path(sys.executable), Path.cwd())
        result = run_in_vm(
            command, args.outdir, timeout_s=args.timeout, boot_timeout_s=args.boot_timeout,
            memory=args.memory, cpus=args.cpus, pack=pack, pack_exclude=args.pack_exclude,
        )
    except VmError as exc:
        sys.stderr.write(f"vcan_vm: error: {exc}\n")
        return EXIT_VM_ERROR
    if not args.quiet:
        copy_file_to(result.stdout_path, sys.stdout)
        copy_file_to(result.stderr_path, sys.stderr)
    reason = describe_failure(result)
    if reason is not None:
        sys.stderr.write(f"vcan_vm: error: {reason}\n")
    boot = f"{result.boot_time_s:.1f} s" if result.boot_time_s is not None else "-"
    packed = f" pack={result.pack_time_s:.1f} s" if result.pack_time_s is not None else ""
    sys.stderr.write(
        f"vcan_vm: outdir={result.outdir}{packed} boot={boot} wall={result.wall_time_s:.1f} s "
        f"returncode={result.returncode}\n"
    )
    copy_file_to(result.outdir / IMAGES_FILE, sys.stderr, prefix="vcan_vm: guest ")
    return exit_code(result)


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


if __name__ == "__main__":
    sys.exit(main())
