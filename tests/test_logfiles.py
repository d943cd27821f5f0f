"""Logs in every python-can format: frame-for-frame round trips, the fixed start epoch,
header dates, reproducible bytes, the mf4 extra, and what can-utils and cantools make of
them."""

from __future__ import annotations

import gzip
import io
import shutil
import subprocess
import time
from datetime import UTC, datetime

import can
import cantools
import pytest

from dbc import DBC_PATH
from hil.analysis.logfiles import (
    FORMATS,
    GZ_FORMATS,
    LOG_CHANNEL,
    LOG_EPOCH_S,
    LogWriter,
    read_frames,
)
from hil.cli import main
from tests.fakes import sample_frames

TEXT_AND_BINARY = [s for s in FORMATS if s != ".mf4"] + [f"{s}.gz" for s in GZ_FORMATS]
#: Formats whose bytes do not depend on the wall clock (SQLite batches by wall time,
#: MDF writes the wall-clock time into its header).
REPRODUCIBLE = [s for s in TEXT_AND_BINARY if s != ".db"]


def write(path, frames, **kwargs):
    log = LogWriter(path, **kwargs)
    for msg in frames:
        log.on_message_received(msg)
    log.stop()
    return path


def assert_same_frames(back, frames, epoch=LOG_EPOCH_S):
    assert len(back) == len(frames)
    for got, want in zip(back, frames, strict=True):
        assert got.arbitration_id == want.arbitration_id
        assert bytes(got.data) == bytes(want.data)
        assert got.timestamp - epoch == pytest.approx(want.timestamp, abs=1.5e-6)


@pytest.mark.parametrize("suffix", TEXT_AND_BINARY)
def test_every_format_round_trips_frame_for_frame(tmp_path, suffix):
    frames = sample_frames(1500)  # > 500: the SQLite writer's batch size
    log = write(tmp_path / f"run{suffix}", frames)
    back = list(read_frames(log))
    # python-can's ASC reader gives times from the start of the measurement
    assert_same_frames(back, frames, epoch=0.0 if ".asc" in suffix else LOG_EPOCH_S)


@pytest.mark.parametrize("suffix", REPRODUCIBLE)
def test_same_frames_same_bytes_whatever_the_clock_and_zone(tmp_path, monkeypatch, suffix):
    frames = sample_frames(300)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    first = write(tmp_path / "a" / f"run{suffix}", frames).read_bytes()
    monkeypatch.setenv("TZ", "America/New_York")
    time.tzset()
    try:
        time.sleep(0.01)  # another wall-clock time
        second = write(tmp_path / "b" / f"run{suffix}", frames).read_bytes()
    finally:
        monkeypatch.delenv("TZ")
        time.tzset()
    assert first == second


def test_header_dates_are_the_run_start(tmp_path):
    frames = sample_frames(10)
    asc = write(tmp_path / "run.asc", frames).read_text().splitlines()
    assert asc[0] == "date Mon Jan 01 00:00:00.0 2024"
    assert "Begin Triggerblock Mon Jan 01 00:00:00.0 2024" in asc
    blf = can.BLFReader(str(write(tmp_path / "run.blf", frames)))
    assert blf.start_timestamp == LOG_EPOCH_S
    assert datetime.fromtimestamp(blf.start_timestamp, UTC).year == 2024
    trc = write(tmp_path / "run.trc", frames).read_text()
    assert "Start time: 2024-01-01 00:00:00+00:00" in trc and str(tmp_path) not in trc
    first = write(tmp_path / "run.log", frames).read_text().splitlines()[0]
    assert first.startswith(f"({LOG_EPOCH_S}.000000) {LOG_CHANNEL} ")


def test_gzip_header_has_no_clock_and_no_name(tmp_path):
    data = write(tmp_path / "run.log.gz", sample_frames(5)).read_bytes()
    assert data[4:8] == b"\x00\x00\x00\x00"  # MTIME
    assert not data[3] & 0x08  # no FNAME
    assert gzip.decompress(data).startswith(f"({LOG_EPOCH_S}".encode())


def test_live_monitor_log_keeps_time_and_channel(tmp_path):
    frames = sample_frames(3)
    for msg in frames:
        msg.timestamp += 1.7e9
        msg.channel = "vcan0"
    log = write(tmp_path / "live.log", frames, epoch_s=0.0, channel=None)
    back = list(read_frames(log))
    assert_same_frames(back, frames, epoch=0.0)
    assert back[0].channel == "vcan0"


def test_mf4_round_trip_with_the_extra(tmp_path):
    pytest.importorskip("asammdf")
    frames = sample_frames(200)
    assert_same_frames(list(read_frames(write(tmp_path / "run.mf4", frames))), frames)


def test_mf4_header_starts_at_the_log_epoch_in_asammdf(tmp_path):
    """asammdf shows the run from t = 0 on 2024-01-01 (python-can puts the wall clock in
    the header: the frames were then years before the start)."""
    asammdf = pytest.importorskip("asammdf")
    frames = sample_frames(20)
    mdf = asammdf.MDF(write(tmp_path / "run.mf4", frames))
    assert mdf.header.start_time == datetime.fromtimestamp(LOG_EPOCH_S, UTC)
    times = [t for g in range(len(mdf.groups)) for t in mdf.get_master(g)]
    assert sorted(times) == pytest.approx([m.timestamp for m in frames], abs=1e-6)


def test_mf4_without_the_extra_is_one_line(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "asammdf" else real(name, *a))
    assert main(["run", "-q", "--log", str(tmp_path / "run.mf4")]) == 1
    err = capsys.readouterr().err
    assert "pip install 'inpipe[mf4]'" in err and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils not installed")
def test_can_utils_log2asc_reads_our_candump_log(tmp_path):
    """``log2asc`` of a candump log: one header block, every frame at its time (with logs
    starting at t = 0 it wrote a header per second and shifted the frames)."""
    frames = sample_frames(3000)  # 3 s
    log = write(tmp_path / "run.log", frames)
    out = tmp_path / "x.asc"
    subprocess.run(["log2asc", "-I", str(log), "-O", str(out), LOG_CHANNEL], check=True,
                   timeout=60)
    text = out.read_text()
    assert text.count("date ") == 1 and "2024" in text.splitlines()[0]
    back = list(can.ASCReader(str(out)))
    assert_same_frames(back, frames, epoch=back[0].timestamp)


def test_cantools_decodes_every_frame_of_a_run_log(short_run, capsys, monkeypatch):
    """``cantools decode --single-line dbc/inpipe.dbc < run.log`` (cantools' own command,
    in process): every frame of a run is one of the DBC's."""
    monkeypatch.setattr("sys.argv", ["cantools", "decode", "--single-line", str(DBC_PATH)])
    monkeypatch.setattr("sys.stdin", io.StringIO(short_run.log.read_text()))
    cantools._main()
    lines = capsys.readouterr().out.splitlines()
    report = short_run.result.report.to_json()
    assert len(lines) == report["bus"]["frames"]
    assert not [line for line in lines if "Unknown frame id" in line or "::" not in line]
    assert sum("SIM_Sync(" in line for line in lines) == report["bus"]["by_message"]["SIM_Sync"]
