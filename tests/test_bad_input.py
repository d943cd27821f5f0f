"""Bad input to the commands: one line on stderr, exit 1 (2 for argparse), nothing
created, no existing file touched; physically impossible set-ups rejected with the
reason; outputs with ordinary permissions; ``--bitrate`` reaches the bus."""

from __future__ import annotations

import stat

import pytest

from hil.analysis.logfiles import LogWriter
from hil.overrides import apply_network_overrides
from sim_plant import PAPER_ROBOT, load_network
from tests.fakes import sample_frames
from tests.helpers import SHORT, one_line_error

SHORT_TEXT = SHORT.read_text()


NETWORKS = {
    "tiny": 'pipe_inner_radius_mm = 137.96\n[[segment]]\nname = "in"\nkind = "straight"\n'
            "length_mm = 150.0\n",
    "equal": 'pipe_inner_radius_mm = 137.96\n[[segment]]\nname = "in"\nkind = "straight"\n'
             "length_mm = 200.0\n",
    "bend720": SHORT_TEXT.replace("angle_deg = 45.0", "angle_deg = 720.0"),
    "plane": SHORT_TEXT.replace("angle_deg = 45.0", "angle_deg = 45.0\nplane_deg = 1e300"),
    "radius": SHORT_TEXT.replace("pipe_inner_radius_mm = 137.96",
                                 "pipe_inner_radius_mm = 1e-300"),
    "preload": SHORT_TEXT + "[robot]\nspring_preload_mm = 17.0\n",
    "halfcount": SHORT_TEXT + "[robot]\nshaft_encoder_cpr = 2048.5\n",
    "empty": "pipe_inner_radius_mm = 100\n",
}


@pytest.mark.parametrize(("network", "args", "needle"), [
    ("tiny", [], "150.0 mm long, not longer than the 200 mm robot"),
    ("equal", [], "200.0 mm long, not longer than the 200 mm robot"),
    ("short", ["--param", "robot_length_mm=1000"], "not longer than the 1000 mm robot"),
    ("short", ["--param", "supply_voltage_v=0"], "supply_voltage_v: 0 is outside its"),
    ("short", ["--param", "supply_voltage_v=5"], "beyond the motor's no-load speed"),
    ("short", ["--param", "input_speed_rpm=0"], "input_speed_rpm: 0 is outside its"),
    ("short", ["--param", "differential_ratio=1e-300"], "outside its physical range 1..100"),
    ("short", ["--param", "differential_ratio=1"], "beyond the firmware's limit"),
    ("short", ["--param", "mass_kg=1e-300"], "mass_kg: 1e-300 is outside its physical range"),
    ("short", ["--param", "spring_preload_mm=17"], "beyond the linkage's maximum compression"),
    ("short", ["--param", "shaft_encoder_cpr=2048.5"], "is not an integer"),
    ("preload", [], "beyond the linkage's maximum compression"),
    ("bend720", [], "runs into its own pipe"),
    ("plane", [], "'plane_deg': must be within -360..360"),
    ("radius", [], "smaller than the 80 mm sprocket"),
    ("halfcount", [], "'shaft_encoder_cpr': expected an integer"),
    ("empty", [], "need at least one [[segment]]"),
])
def test_impossible_setups_rejected_with_the_reason(tmp_path, capsys, monkeypatch, network,
                                                    args, needle):
    monkeypatch.chdir(tmp_path)
    net = SHORT if network == "short" else tmp_path / f"{network}.toml"
    if network != "short":
        net.write_text(NETWORKS[network])
    before = set(tmp_path.iterdir())
    err = one_line_error(capsys, ["run", "--network", str(net), *args, "--log", "r.log",
                                  "--json", "r.json"])
    assert needle in err
    assert set(tmp_path.iterdir()) == before  # nothing created, not even a temp file


def test_drive_too_weak_for_the_climb(capsys):
    err = one_line_error(capsys, ["run", "-q", "--param", "worm_ratio=0.3"])
    assert "cannot hold the robot on its steepest section (90 deg)" in err


def test_integer_parameters_in_a_network_robot_table(tmp_path):
    net = tmp_path / "int.toml"
    net.write_text(SHORT_TEXT + "[robot]\nshaft_encoder_cpr = 2048\nmass_kg = 6\n")
    params = apply_network_overrides(PAPER_ROBOT, load_network(net))
    assert params.shaft_encoder_cpr == 2048 and isinstance(params.shaft_encoder_cpr, int)
    assert params.mass_kg == 6.0


@pytest.mark.parametrize("failure", [
    ["--network", "EMPTY"],
    ["--network", str(SHORT), "--interface", "nosuchbus", "--allow-transmit"],
])
def test_a_failed_run_keeps_an_existing_log(tmp_path, capsys, monkeypatch, failure):
    """``echo keep > p.log; inpipe run --network empty.toml --log p.log`` keeps p.log."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty.toml").write_text(NETWORKS["empty"])
    (tmp_path / "p.log").write_text("keep\n")
    argv = ["run", "-q", *[a.replace("EMPTY", "empty.toml") for a in failure], "--log",
            "p.log"]
    one_line_error(capsys, argv)
    assert (tmp_path / "p.log").read_text() == "keep\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty.toml", "p.log"]


def test_json_to_a_folder_fails_before_the_run(tmp_path, capsys):
    err = one_line_error(capsys, ["run", "--network", str(SHORT), "--json",
                                  str(tmp_path)])
    assert "cannot write JSON report: it is a folder" in err  # one line: no progress


@pytest.mark.parametrize("argv", [["run", "--bitrate", "0"], ["run", "--bitrate", "fast"],
                                  ["monitor", "--bitrate", "2000000"]])
def test_bad_bitrate(capsys, argv):
    err = one_line_error(capsys, argv, code=2)
    assert "bit rate" in err


def test_run_outputs_mode_and_bitrate(cli_short_run):
    """The JSON report, the log and the plot get 0666 less the umask (0644 here), no
    temporary file stays behind; ``--bitrate`` reaches python-can for every node's bus."""
    assert cli_short_run.status == 0, cli_short_run.err
    assert cli_short_run.bitrates == [250000] * 3
    folder = cli_short_run.folder
    for name in ("r.json", "r.log", "r.png"):
        assert stat.S_IMODE((folder / name).stat().st_mode) == 0o644, name
    assert sorted(p.name for p in folder.iterdir()) == ["r.json", "r.log", "r.png"]


@pytest.mark.parametrize(("content", "name", "needle"), [
    (bytes(range(256)) * 16, "bin.log", "not a readable candump log"),
    (bytes(range(256)) * 16, "junk.blf", "not a readable blf log"),
    (b"", "empty.log", "no frames (empty log)"),
    (b"hello\n", "notes.txt", "log suffix must be one of"),
    (b"(1.0) can0 123#0102\n(1.1) can0 124#01020304\n", "foreign.log",
     "not a log of an inpipe run"),
])
def test_replay_bad_logs_one_line(tmp_path, capsys, content, name, needle):
    log = tmp_path / name
    log.write_bytes(content)
    err = one_line_error(capsys, ["replay", "--network", str(SHORT), str(log)])
    assert needle in err


def test_replay_truncated_blf_names_the_truncation(tmp_path, capsys):
    log = tmp_path / "run.blf"
    writer = LogWriter(log)
    for msg in sample_frames(4000):
        writer.on_message_received(msg)
    writer.stop()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(log.read_bytes()[: log.stat().st_size // 2])
    err = one_line_error(capsys, ["replay", "--network", str(SHORT), str(cut)])
    assert "truncated blf log" in err
