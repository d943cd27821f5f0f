"""The VM runner's host side (devtools/vcan_vm.py, ``inpipe vm``), with a stand-in for vng.

The stand-in plays the guest: it reads ``--rwdir`` and ``--exec`` like vng and, by its
mode, boots and runs the command script, boots without vcan0, or never boots.
"""

from __future__ import annotations

import stat
import sys
from pathlib import Path

import pytest

from devtools import vcan_vm
from hil.cli import main as cli_main

FAKE_VNG = """#!{python}
import subprocess, sys, time
args = sys.argv[1:]
out = args[args.index("--rwdir") + 1]
mode = "{mode}"
open(out + "/argv.txt", "w").write("\\n".join(args))
if mode == "silent":
    time.sleep(30)
    sys.exit(0)
open(out + "/guest-booted", "w").write("booted")
if mode == "no-vcan":
    print("modprobe: FATAL: Module vcan not found")
    sys.exit(0)
open(out + "/guest-vcan-up", "w").write("up")
with open(out + "/guest-stdout.txt", "wb") as o, open(out + "/guest-stderr.txt", "wb") as e:
    rc = subprocess.call(["sh", out + "/guest-command.sh"], stdout=o, stderr=e)
open(out + "/guest-returncode", "w").write(str(rc))
"""


def _fake_vng(tmp_path: Path, mode: str) -> Path:
    vng = tmp_path / "bin" / "vng"
    vng.parent.mkdir()
    vng.write_text(FAKE_VNG.format(python=sys.executable, mode=mode))
    vng.chmod(vng.stat().st_mode | stat.S_IXUSR)
    return vng


def _kernel(tmp_path: Path) -> Path:
    kernel = tmp_path / "vmlinuz-test"
    kernel.write_bytes(b"not a kernel")
    return kernel


def test_guest_command_runs_and_its_status_and_output_come_back(tmp_path: Path) -> None:
    result = vcan_vm.run_in_vm(["sh", "-c", "echo hello; echo oops >&2; exit 7"],
                               tmp_path / "out", timeout_s=60, vng=_fake_vng(tmp_path, "ok"),
                               kernel=_kernel(tmp_path), cwd=tmp_path)
    assert (result.booted, result.vcan_up, result.returncode) == (True, True, 7)
    assert result.stdout_path.read_text() == "hello\n"
    assert result.stderr_path.read_text() == "oops\n"
    assert vcan_vm.describe_failure(result) is None
    assert vcan_vm.exit_code(result) == 7
    argv = (tmp_path / "out" / "argv.txt").read_text().splitlines()
    assert argv[argv.index("--memory") + 1] == vcan_vm.DEFAULT_MEMORY
    assert "--disable-kvm" in argv


def test_vng_command_and_guest_setup() -> None:
    argv = vcan_vm.build_vng_command(Path("/x/vng"), Path("/boot/k"), Path("/o"),
                                     memory="3G", cpus=1)
    assert argv[argv.index("--memory") + 1] == "3G"
    assert argv[argv.index("--cpus") + 1] == "1"
    setup = argv[argv.index("--exec") + 1]
    # the receive buffers are raised before vcan0 is set up and the command runs
    assert setup.index("rmem_default") < setup.index("modprobe vcan")
    assert f"echo {vcan_vm.GUEST_RMEM_BYTES} >/proc/sys/net/core/rmem_max" in setup


def test_vm_without_vcan_says_so(tmp_path: Path) -> None:
    result = vcan_vm.run_in_vm(["true"], tmp_path / "out", timeout_s=60,
                               vng=_fake_vng(tmp_path, "no-vcan"), kernel=_kernel(tmp_path))
    reason = vcan_vm.describe_failure(result)
    assert reason is not None and "vcan0 could not be set up" in reason
    assert vcan_vm.exit_code(result) == vcan_vm.EXIT_VCAN_FAILED


def test_vm_that_never_boots_is_retried_once_then_reported(tmp_path: Path) -> None:
    result = vcan_vm.run_in_vm(["true"], tmp_path / "out", timeout_s=60, boot_timeout_s=1.0,
                               vng=_fake_vng(tmp_path, "silent"), kernel=_kernel(tmp_path))
    assert result.attempts == 2 and not result.booted
    reason = vcan_vm.describe_failure(result)
    assert reason is not None and reason.startswith("VM did not start after 2 attempt(s)")
    assert vcan_vm.exit_code(result) == vcan_vm.EXIT_NOT_BOOTED


def test_missing_vng_or_kernel_is_one_clear_error(tmp_path: Path) -> None:
    with pytest.raises(vcan_vm.VmError, match=r"vng executable .* not found"):
        vcan_vm.run_in_vm(["true"], tmp_path, vng=tmp_path / "nope")
    with pytest.raises(vcan_vm.VmError, match=r"kernel image .* not found"):
        vcan_vm.run_in_vm(["true"], tmp_path, vng=_fake_vng(tmp_path, "ok"),
                          kernel=tmp_path / "nope")


@pytest.mark.parametrize("args, message", [
    (["vm", "--memory", "lots", "--", "true"], "expected a size such as 2G"),
    (["vm", "--cpus", "0", "--", "true"], "expected a positive whole number"),
    (["vm"], "no command given"),
])
def test_inpipe_vm_bad_arguments(args: list[str], message: str,
                                 capsys: pytest.CaptureFixture[str]) -> None:
    try:
        status = cli_main(args)
    except SystemExit as exc:  # argparse's own usage errors
        status = exc.code if isinstance(exc.code, int) else 2
    err = capsys.readouterr().err
    assert status == 2
    assert message in err
    assert "Traceback" not in err
