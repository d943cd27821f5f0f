"""The command line: the run command's outputs and one-line errors for bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import ROOT


def inpipe(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "hil.cli", *args], capture_output=True,
                          text=True, cwd=str(cwd), timeout=300)


def test_run_writes_json_log_and_plot(short_network, tmp_path):
    out = inpipe("run", "--network", str(short_network), "--json", str(tmp_path / "r.json"),
                 "--log", str(tmp_path / "r.asc"), "--plot", str(tmp_path / "r.png"), "-q")
    assert out.returncode == 0, out.stderr
    assert "traverse time" in out.stdout
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["scenario"] == "short" and report["outcome"] == "completed"
    assert (tmp_path / "r.asc").read_text().startswith("date")
    assert (tmp_path / "r.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("args", "needle"), [
    (["--orientation", "north"], "not an angle"),
    (["--orientation", "nan"], "not a finite angle"),
    (["--differential", "magic"], "invalid choice"),
    (["--seed", "-1"], "seed must be"),
    (["--network", "/nonexistent/net.toml"], "network file not found"),
    (["--log", "/nonexistent/dir/run.log"], "does not exist"),
    (["--log", "run.txt"], "log suffix"),
    (["--param", "mass_kg=heavy"], "not a number"),
    (["--param", "warp=9"], "unknown parameter"),
    (["--interface", "nosuchbus", "--allow-transmit"], "cannot open CAN bus"),
    (["--interface", "socketcan", "--channel", "vcan0"], "pass --allow-transmit"),
    (["--faults", "nosuchplan"], "no such fault plan"),
])
def test_bad_input_one_line_error(tmp_path, args, needle):
    out = inpipe("run", "-q", *args, cwd=tmp_path)
    assert out.returncode != 0
    assert needle in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_malformed_network_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('pipe_inner_radius_mm = 100\n[[segment]]\nname = "x"\nkind = "bend"\n')
    out = inpipe("run", "-q", "--network", str(bad))
    assert out.returncode == 1
    assert out.stderr.count("\n") == 1
    assert "segment 1 (x): field 'angle_deg': missing" in out.stderr


def test_unwritable_log(short_network, tmp_path):
    target = tmp_path / "run.log"
    target.mkdir()  # a folder where the log should go: unwritable even for root
    out = inpipe("run", "-q", "--network", str(short_network), "--log", str(target))
    assert out.returncode == 1
    assert "cannot write log" in out.stderr and "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1


@pytest.mark.parametrize("command", ["plant", "firmware", "host"])
def test_nodes_transmit_on_a_real_bus_only_with_allow_transmit(command, tmp_path):
    out = inpipe(command, "--interface", "socketcan", "--channel", "can0", cwd=tmp_path)
    assert out.returncode == 1
    assert "pass --allow-transmit" in out.stderr and "Traceback" not in out.stderr
    assert out.stderr.count("\n") == 1
