"""An interrupted run keeps what it recorded (docs/interrupted-runs.md).

- SIGINT/SIGTERM of ``inpipe run`` (both clocks), ``inpipe faults`` and ``inpipe plant``:
  exit 130/143 with one stderr line; the log of what was recorded and the JSON with
  ``outcome: "interrupted"`` are written; in lockstep the log is the first part of the
  uninterrupted run's log, byte for byte; nothing else is left in the folder.
- While a run records, an existing file at the log's path stays as it was; the frames go
  to the visible ``<log>.partial``.
- SIGKILL of ``inpipe plant``: the partial file decodes (``inpipe decode``), is the first
  part of the run's log and grew while the run went on; no hidden file.
- SIGTERM of ``inpipe firmware`` while it drives: its last motor command is a BRAKE.

The three-process cases run on udp_multicast in a private network namespace
(tests/multicast.py); the wall-clock ones are marked ``realtime`` and kept loose.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import hil.analysis.recorder
from dbc import load_codec
from hil.analysis.logfiles import FORMATS, GZ_FORMATS, LogWriter, read_frames
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
from tests.fakes import sample_frames
from tests.helpers import DATA, ROOT, SHORT, cli
from tests.multicast import run_three

GOLDEN = DATA / "golden-short-seed1.log"
SIGNALS = [signal.SIGINT, signal.SIGTERM]
#: The frame at which the in-process runs send themselves the signal.
AT_FRAME = 4000
NETWORK = DATA / "one-bend.toml"
SEED = 5


def _signal_at_frame(monkeypatch, signum, at=AT_FRAME, check=None, times=1):
    """Make the recorder send ``signum`` to this process (``times`` times) when it
    records frame ``at``; ``check()`` first, to look at the files while the run
    records."""
    real = hil.analysis.recorder.Recorder.record
    seen = [0]

    def record(self, msg):
        real(self, msg)
        seen[0] += 1
        if seen[0] == at:
            if check is not None:
                check()
            for _ in range(times):
                os.kill(os.getpid(), signum)

    monkeypatch.setattr(hil.analysis.recorder.Recorder, "record", record)


def _only_line(err: str, signum: int) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert f"interrupted ({signal.Signals(signum).name})" in lines[0]
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_lockstep_run_interrupted_keeps_the_first_part_of_its_log(tmp_path, capsys,
                                                                  monkeypatch, signum):
    log, report = tmp_path / "r.log", tmp_path / "r.json"
    log.write_text("keep\n")
    during: dict[str, object] = {}

    def look() -> None:  # while the run records: the old file untouched, a visible partial
        during["target"] = log.read_text()
        during["files"] = sorted(p.name for p in tmp_path.iterdir())

    _signal_at_frame(monkeypatch, signum, check=look)
    status = cli(["run", "-q", "--network", str(SHORT), "--seed", "1", "--log", str(log),
                  "--json", str(report)])
    assert status == 128 + signum
    line = _only_line(capsys.readouterr().err, signum)
    assert "(outcome interrupted)" in line and str(log) in line
    assert during == {"target": "keep\n", "files": ["r.log", "r.log.partial"]}
    data = log.read_bytes()
    golden = GOLDEN.read_bytes()
    assert data.endswith(b"\n") and len(data.splitlines()) >= AT_FRAME
    assert golden.startswith(data) and len(data) < len(golden)
    assert json.loads(report.read_text())["outcome"] == "interrupted"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json", "r.log"]


def test_a_second_signal_stops_at_once_and_keeps_the_log(tmp_path, capsys, monkeypatch):
    """A second Ctrl-C does not wait for the cycle's end: the run stops where it is, the
    log of what was recorded replaces the target all the same (no JSON: no report)."""
    _signal_at_frame(monkeypatch, signal.SIGINT, times=2)
    log = tmp_path / "r.log"
    status = cli(["run", "-q", "--network", str(SHORT), "--log", str(log)])
    assert status == 130
    _only_line(capsys.readouterr().err, signal.SIGINT)
    assert GOLDEN.read_bytes().startswith(log.read_bytes())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.log"]


def test_faults_campaign_interrupted_keeps_its_rows(tmp_path, capsys, monkeypatch):
    _signal_at_frame(monkeypatch, signal.SIGTERM)
    report = tmp_path / "rows.json"
    status = cli(["faults", "host-silence", "drop5-flip1", "--network", str(SHORT), "-q",
                  "--json", str(report)])
    assert status == 143
    captured = capsys.readouterr()
    _only_line(captured.err, signal.SIGTERM)
    rows = json.loads(report.read_text())
    assert [(r["plan"], r["outcome"]) for r in rows] == [("host-silence", "interrupted")]
    assert "interrupted" in captured.out  # the table of the rows so far


@pytest.mark.parametrize("suffix", [s for s in FORMATS if s != ".mf4"] +
                         [f"{s}.gz" for s in GZ_FORMATS])
def test_every_format_records_into_a_readable_candump_partial(tmp_path, suffix):
    """Whatever the target's format, the frames go to ``<target>.partial`` (candump,
    flushed every FLUSH_INTERVAL_S), readable while recording; stop() leaves the target
    alone in the folder, discard() leaves nothing."""
    frames = sample_frames(600)
    target = tmp_path / f"run{suffix}"
    writer = LogWriter(target)
    for msg in frames[:300]:
        writer.on_message_received(msg)
    writer.flush()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"run{suffix}.partial"]
    assert len(list(read_frames(tmp_path / f"run{suffix}.partial"))) == 300
    for msg in frames[300:]:
        writer.on_message_received(msg)
    writer.stop()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"run{suffix}"]
    assert len(list(read_frames(target))) == len(frames)
    dropped = LogWriter(tmp_path / f"other{suffix}")
    dropped.on_message_received(frames[0])
    dropped.discard()
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"run{suffix}"]


def test_a_torn_last_line_of_a_partial_is_left_out(tmp_path):
    """A run killed in the middle of a write leaves half a line: the reader stops at the
    last whole one."""
    partial = tmp_path / "k.log.partial"
    writer = LogWriter(tmp_path / "k.log")
    for msg in sample_frames(10):
        writer.on_message_received(msg)
    writer.flush()
    whole = partial.read_text()
    partial.write_text(whole + whole.splitlines()[0][:17])
    assert len(list(read_frames(partial))) == 10
    writer.discard()


def _start(argv: list[str], cwd: Path) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "hil.cli", *argv], cwd=cwd, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})


def _wait_for_data(path: Path, proc: subprocess.Popen[str], timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not (path.exists() and path.stat().st_size > 0):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, f"{path} still empty after {timeout_s:g} s"
        time.sleep(0.05)


@pytest.mark.realtime
@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_wall_clock_run_interrupted(tmp_path, quiet_background, signum):
    proc = _start(["run", "--clock", "wall", "-q", "--network", str(DATA / "climb.toml"),
                   "--log", "w.log", "--json", "w.json"], tmp_path)
    _wait_for_data(tmp_path / "w.log.partial", proc)  # the first flush: it records
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signum, err
    _only_line(err, signum)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w.json", "w.log"]
    report = json.loads((tmp_path / "w.json").read_text())
    assert report["outcome"] == "interrupted"
    frames = list(read_frames(tmp_path / "w.log"))
    assert report["bus"]["frames"] == len(frames) > 0


@pytest.fixture(scope="module")
def single_log(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The single-process lockstep log of the three-process cases' scenario."""
    log = tmp_path_factory.mktemp("single") / "single.log"
    run_lockstep(Scenario(network=NETWORK, seed=SEED), log_path=log)
    return log.read_bytes()


SCENARIO = ["--network", str(NETWORK), "--seed", str(SEED)]
PLANT = ["-q", "--firmware-timeout", "15", "--host-timeout", "15"]
#: Shell: wait until the plant's partial log has its first flush.
RECORDING = ('until [ -s "$out/p.log.partial" ]; do sleep 0.05; done\n')


@pytest.mark.slow
@pytest.mark.parametrize("signum", SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_plant_interrupted_keeps_the_first_part_of_the_log(multicast, tmp_path, single_log,
                                                           signum):
    run = run_three(tmp_path, SCENARIO,
                    [*PLANT, "--log", str(tmp_path / "p.log"), "--json",
                     str(tmp_path / "p.json")],
                    # early in the run (the first flush seen), not after a fixed 1 s
                    # that a fast run on an idle machine outlived
                    event=RECORDING + f"kill -{signal.Signals(signum).name[3:]} $plant")
    assert run["rc"]["plant"] == 128 + signum, run["stderr"]
    _only_line(run["stderr"]["plant"], signum)
    data = (tmp_path / "p.log").read_bytes()
    assert data.endswith(b"\n") and single_log.startswith(data) and len(data) < len(single_log)
    assert json.loads((tmp_path / "p.json").read_text())["outcome"] == "interrupted"
    assert not (tmp_path / "p.log.partial").exists()
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.slow
def test_killed_plant_leaves_a_decodable_partial_log(multicast, tmp_path, single_log, capsys):
    """SIGKILL cannot be handled: what the plant flushed (at least every half second)
    is in p.log.partial, the first part of the run's log; the partial grew between a
    first count and the kill (it is flushed while the run goes on, not only at its end);
    the existing p.log is untouched, nothing hidden is left."""
    (tmp_path / "p.log").write_text("keep\n")
    # kill once the partial has grown after a first count (a flush while the run goes
    # on), whatever the machine's speed: a fixed sleep let a fast run finish first
    event = (RECORDING + 'grep -c "" "$out/p.log.partial" >"$out/lines-before"\n'
             'until [ "$(grep -c "" "$out/p.log.partial")" -gt '
             '"$(cat "$out/lines-before")" ]; do sleep 0.02; done\n'
             "kill -KILL $plant\n")
    run = run_three(tmp_path, SCENARIO, [*PLANT, "--log", str(tmp_path / "p.log")], event)
    assert run["rc"]["plant"] == 128 + signal.SIGKILL
    assert (tmp_path / "p.log").read_text() == "keep\n"  # the target untouched
    partial = tmp_path / "p.log.partial"
    text = partial.read_text()
    complete = text[: text.rfind("\n") + 1]
    assert single_log.startswith(complete.encode())
    before = int((tmp_path / "lines-before").read_text())
    assert complete.count("\n") > before  # flushed again in the 2 s before the kill
    assert cli(["decode", str(partial)]) == 0
    decoded = capsys.readouterr().out
    assert decoded.count("FW_MotorCommand") == complete.count(" 100#")
    frames = list(read_frames(partial))
    assert len(frames) == complete.count("\n")
    codec = load_codec()  # cantools with the DBC: every frame decodes, E2E intact
    assert all(codec.decode(msg).name for msg in frames)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]


def _first_drive_line(log: bytes, folder: Path) -> int:
    """The line of a candump log with its first DRIVE motor command."""
    path = folder / "reference.log"
    path.write_bytes(log)
    codec = load_codec()
    drive = {v: k for k, v in codec.choices("FW_MotorCommand", "Mode").items()}["DRIVE"]
    for number, msg in enumerate(read_frames(path), 1):
        d = codec.decode(msg)
        if d.name == "FW_MotorCommand" and int(d.signals["Mode"]) == drive:
            return number
    raise AssertionError("the reference run never drives")


@pytest.mark.slow
def test_firmware_interrupted_while_driving_brakes(multicast, tmp_path, single_log):
    """SIGTERM of the firmware once the plant's log shows it driving (lockstep: as in
    the single-process run): its last motor command is BRAKE (sent at the signal), then
    it exits 143 with one line; the plant, without motor commands, ends the run as
    failed."""
    driving = _first_drive_line(single_log, tmp_path) + 200
    event = (f'until [ "$(grep -c "" "$out/p.log.partial" 2>/dev/null)" -gt {driving} ]; '
             "do sleep 0.05; done\nkill -TERM $fw\n")
    run = run_three(tmp_path, SCENARIO,
                    ["-q", "--firmware-timeout", "3", "--host-timeout", "15", "--log",
                     str(tmp_path / "p.log")], event)
    assert run["rc"]["fw"] == 143, run["stderr"]
    fw_lines = run["stderr"]["fw"].splitlines()
    assert fw_lines[0].startswith("inpipe firmware: listening on") and len(fw_lines) == 2
    assert "interrupted (SIGTERM): sent BRAKE" in fw_lines[1]
    assert run["rc"]["plant"] == 1  # no motor command for 3 s: failed, braked
    codec = load_codec()
    mode = codec.choices("FW_MotorCommand", "Mode")
    modes = [mode[int(d.signals["Mode"])] for d in map(codec.decode,
                                                       read_frames(tmp_path / "p.log"))
             if d.name == "FW_MotorCommand"]
    assert modes[-1] == "BRAKE" and "DRIVE" in modes  # it was driving, then braked


@pytest.mark.realtime
@pytest.mark.slow
def test_wall_clock_plant_interrupted(multicast, quiet_background, tmp_path):
    run = run_three(tmp_path, [*SCENARIO, "--clock", "wall"],
                    ["-q", "--log", str(tmp_path / "p.log"), "--json",
                     str(tmp_path / "p.json")],
                    event=RECORDING + "sleep 1; kill -TERM $plant")
    assert run["rc"]["plant"] == 143, run["stderr"]
    _only_line(run["stderr"]["plant"], signal.SIGTERM)
    report = json.loads((tmp_path / "p.json").read_text())
    assert report["outcome"] == "interrupted"
    assert report["bus"]["frames"] == len(list(read_frames(tmp_path / "p.log"))) > 0
    assert not (tmp_path / "p.log.partial").exists()
