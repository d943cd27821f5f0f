"""The command line: the run command's outputs and one-line errors for bad input (in
process), and one smoke test of the installed ``inpipe`` entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.fakes import sample_frames
from tests.helpers import SHORT, one_line_error


def test_run_writes_json_log_and_plot(cli_short_run):
    assert cli_short_run.status == 0, cli_short_run.err
    assert "traverse time" in cli_short_run.out
    assert cli_short_run.err == ""  # -q: no progress
    folder = cli_short_run.folder
    report = json.loads((folder / "r.json").read_text())
    assert report["scenario"] == "short" and report["outcome"] == "completed"
    assert (folder / "r.log").read_text().startswith("(")  # candump, as the suffix says
    assert (folder / "r.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize(("args", "needle", "code"), [
    (["--orientation", "north"], "not an angle", 2),
    (["--orientation", "nan"], "not a finite angle", 2),
    (["--differential", "magic"], "invalid choice", 2),
    (["--seed", "-1"], "seed must be", 2),
    (["--network", "/nonexistent/net.toml"], "network file not found", 1),
    (["--log", "/nonexistent/dir/run.log"], "does not exist", 1),
    (["--log", "run.txt"], "log suffix", 1),
    (["--param", "mass_kg=heavy"], "not a number", 1),
    (["--param", "warp=9"], "unknown parameter", 1),
    (["--interface", "nosuchbus", "--allow-transmit"], "cannot open CAN bus", 1),
    (["--interface", "socketcan", "--channel", "vcan0"], "pass --allow-transmit", 1),
    (["--faults", "nosuchplan"], "no such fault plan", 1),
])
def test_bad_input_one_line_error(tmp_path, capsys, monkeypatch, args, needle, code):
    monkeypatch.chdir(tmp_path)
    err = one_line_error(capsys, ["run", "-q", *args], code=code)
    assert needle in err
    assert not list(tmp_path.iterdir())  # nothing half-written


def test_malformed_network_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('pipe_inner_radius_mm = 100\n[[segment]]\nname = "x"\nkind = "bend"\n')
    err = one_line_error(capsys, ["run", "-q", "--network", str(bad)])
    assert "segment 1 (x): field 'angle_deg': missing" in err


def test_unwritable_log(tmp_path, capsys):
    target = tmp_path / "run.log"
    target.mkdir()  # a folder where the log should go: unwritable even for root
    err = one_line_error(capsys, ["run", "-q", "--network", str(SHORT), "--log", str(target)])
    assert "cannot write log" in err


@pytest.mark.parametrize("command", ["plant", "firmware", "host"])
def test_nodes_transmit_on_a_real_bus_only_with_allow_transmit(command, tmp_path, capsys,
                                                               monkeypatch):
    monkeypatch.chdir(tmp_path)
    err = one_line_error(capsys, [command, "--interface", "socketcan", "--channel", "can0"])
    assert "pass --allow-transmit" in err


def test_installed_entry_point(tmp_path):
    """The one subprocess: the ``inpipe`` script pip installed (``hil.cli:main``) turns
    main's status into the process's exit status and keeps stdout and stderr apart."""
    from hil.analysis.logfiles import LogWriter

    inpipe = Path(sys.executable).with_name("inpipe")
    log = tmp_path / "run.log"
    writer = LogWriter(log)
    for msg in sample_frames(3):
        writer.on_message_received(msg)
    writer.stop()
    log.write_text(log.read_text() + "garbage\n")
    out = subprocess.run([str(inpipe), "decode", str(log)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 1
    assert [line.split()[1] for line in out.stdout.splitlines()] == [
        "PLANT_MotorEncoder", "FW_Heartbeat", "SIM_Sync"]
    assert out.stderr.splitlines() == [f"{log}:4: not a candump line '(time) channel ID#DATA'",
                                       f"inpipe decode: 1 bad frame(s) in {log}"]


def test_version_is_the_installed_distributions(capsys):
    from importlib import metadata

    from hil.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out == f"inpipe {metadata.version('inpipe')}\n"
