"""``inpipe decode LOG``: every python-can format, choice names and units, bad frames
reported by number, one-line errors for empty and foreign logs, quiet on a closed pipe."""

from __future__ import annotations

import io
import os

import can
import pytest

from dbc import E2EState
from hil.analysis.logfiles import FORMATS, GZ_FORMATS, LogWriter
from hil.cli import main


def frames(codec, n=5):
    e2e = E2EState()
    out = []
    for k in range(n):
        out.append(codec.message("PLANT_MotorEncoder", {"ShaftCount": k, "MotorCurrent": 0.5,
                                                        "SupplyVoltage": 24.0}, e2e,
                                 timestamp=0.02 * k))
        out.append(codec.message("FW_Heartbeat", {"State": 3, "Fault": 0, "AckRequest": 0,
                                                  "ArmToken": 1}, e2e,
                                 timestamp=0.02 * k + 0.001))
    return out


def write_log(path, msgs):
    log = LogWriter(path)
    for msg in msgs:
        log.on_message_received(msg)
    log.stop()


SUFFIXES = [s for s in FORMATS if s != ".mf4"] + [f"{s}.gz" for s in GZ_FORMATS]


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_decode_every_format_with_names_and_units(codec, tmp_path, capsys, suffix):
    log = tmp_path / f"run{suffix}"
    write_log(log, frames(codec))
    assert main(["decode", str(log)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 10
    assert lines[0].startswith("0.000000 PLANT_MotorEncoder ")
    assert "ShaftCount=0 counts" in lines[0] and "MotorCurrent=0.5 A" in lines[0]
    assert "SupplyVoltage=24 V" in lines[0]
    assert lines[1].startswith("0.001000 FW_Heartbeat ")
    assert "State=RUNNING, Fault=NONE" in lines[1]  # choice names, not numbers
    assert lines[8].startswith("0.080000 PLANT_MotorEncoder") and "ShaftCount=4" in lines[8]


def test_decode_reports_bad_lines_and_goes_on(codec, tmp_path, capsys):
    log = tmp_path / "run.log"
    write_log(log, frames(codec, 3))
    lines = log.read_text().splitlines()
    good = lines[1]
    head, rest = good.split("#")
    data = rest.split()[0]
    crc_bad = f"{head}#{int(data[:2], 16) ^ 0x01:02X}{data[2:]}"  # one bit of the CRC byte
    lines[1] = good[: len(good) // 2]  # truncated
    lines.insert(3, "garbage \x00 line")
    lines.insert(4, crc_bad)
    lines.append("(1.0) inpipe 7FF#00")
    log.write_text("\n".join(lines) + "\n")
    assert main(["decode", str(log)]) == 1
    out = capsys.readouterr()
    decoded = out.out.splitlines()
    assert len(decoded) == 6 and decoded[-1].endswith(" 7FF [1] 00")  # another node's
    err = out.err.splitlines()
    assert any(f"{log}:2:" in e for e in err)
    assert any(f"{log}:4:" in e for e in err)
    assert any(f"{log}:5:" in e and "E2E CRC mismatch" in e for e in err)
    assert not any(f"{log}:9:" in e for e in err)
    assert "not ours: 1 other nodes' frame(s) (IDs 7FF x1)" in err[-2]
    assert err[-1].endswith(f"3 bad frame(s) in {log}")


def prototype_bus_log(codec, path):
    """Our frames and what a prototype's bus also carries: another ECU's 11- and 29-bit
    frames, a remote frame, an error frame and a CAN FD frame in candump's ``##``
    syntax."""
    write_log(path, frames(codec, 2))
    ours = path.read_text().splitlines()
    foreign = ["(1704067200.003000) can0 1A3#0102030405060708",
               "(1704067200.004000) can0 18FF1234#AABBCC",
               "(1704067200.005000) can0 321#R2",
               "(1704067200.006000) can0 20000080#0000000000000000",
               "(1704067200.007000) can0 123##1" + "11" * 12]
    path.write_text("\n".join(ours[:2] + foreign + ours[2:]) + "\n")


def test_decode_a_prototypes_bus_shows_and_counts_what_is_not_ours(codec, tmp_path, capsys):
    log = tmp_path / "bus.log"
    prototype_bus_log(codec, log)
    assert main(["decode", str(log)]) == 0
    out = capsys.readouterr()
    lines = [line.split(" ", 1)[1] for line in out.out.splitlines()]
    assert [line.split()[0] for line in lines] == [
        "PLANT_MotorEncoder", "FW_Heartbeat", "1A3", "18FF1234", "REMOTE", "ERROR_FRAME",
        "123", "PLANT_MotorEncoder", "FW_Heartbeat"]
    assert lines[2] == "1A3 [8] 01 02 03 04 05 06 07 08"
    assert lines[3] == "18FF1234 [3] AA BB CC"
    assert lines[4] == "REMOTE 321 [2]"
    assert lines[6] == "123 FD BRS [12] " + " ".join(["11"] * 12)
    assert out.err.splitlines() == [
        "inpipe decode: 4 frame(s) of inpipe.dbc decoded; not ours: 3 other nodes' frame(s) "
        "(IDs 123 x1, 18FF1234 x1, 1A3 x1); 1 remote frame(s); 1 error frame(s)"]


def test_decode_strict_makes_anything_not_ours_an_error(codec, tmp_path, capsys):
    log = tmp_path / "bus.log"
    prototype_bus_log(codec, log)
    assert main(["decode", "--strict", str(log)]) == 1
    out = capsys.readouterr()
    assert len(out.out.splitlines()) == 4
    err = out.err.splitlines()
    assert f"{log}:6: error frame (--strict):" in err[3]
    assert err[-1] == f"inpipe decode: 5 bad frame(s) in {log}"


def test_an_fd_frame_decodes_where_the_dbc_defines_an_fd_message(tmp_path, capsys):
    """A DBC of an FD bus (another project's): its FD message decodes, 64 bytes."""
    dbc = tmp_path / "fd.dbc"
    dbc.write_text('VERSION ""\n\nBS_:\n\nBU_: ECU\n\n'
                   'BO_ 1280 Wide: 64 ECU\n SG_ First : 0|8@1+ (1,0) [0|255] "" ECU\n'
                   ' SG_ Last : 504|8@1+ (0.5,0) [0|127.5] "V" ECU\n\n'
                   'BA_DEF_ "Baudrate" INT 0 1000000;\nBA_DEF_ "BusType" STRING ;\n'
                   'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN",'
                   '"reserved","J1939PG","reserved","reserved","reserved","reserved",'
                   '"reserved","reserved","reserved","reserved","reserved","reserved",'
                   '"StandardCAN_FD","ExtendedCAN_FD";\n'
                   'BA_DEF_DEF_ "Baudrate" 500000;\nBA_DEF_DEF_ "BusType" "CAN FD";\n'
                   'BA_DEF_DEF_ "VFrameFormat" "StandardCAN";\n'
                   'BA_ "Baudrate" 500000;\nBA_ "VFrameFormat" BO_ 1280 14;\n')
    log = tmp_path / "fd.log"
    log.write_text("(1.0) can0 500##1" + "07" + "00" * 62 + "14\n")
    assert main(["decode", "--dbc", str(dbc), str(log)]) == 0
    assert capsys.readouterr().out == "0.000000 Wide First=7, Last=10 V\n"


def test_decode_reports_bad_frames_of_binary_formats_by_number(codec, tmp_path, capsys):
    msgs = frames(codec, 2)
    msgs[2] = can.Message(arbitration_id=msgs[2].arbitration_id, is_extended_id=False,
                          data=bytes([msgs[2].data[0] ^ 0xFF]) + bytes(msgs[2].data[1:]))
    log = tmp_path / "run.blf"
    write_log(log, msgs)
    assert main(["decode", str(log)]) == 1
    out = capsys.readouterr()
    assert len(out.out.splitlines()) == 3
    assert f"{log} frame 3: PLANT_MotorEncoder: E2E CRC mismatch" in out.err


@pytest.mark.parametrize(("content", "suffix", "needle"), [
    (b"", ".log", "no frames (empty log)"),
    (b"", ".blf", "no frames (empty log)"),
    (b"(1.0) can0 123#0102\n(1.1) can0 124#0102030405060708\n", ".log",
     "none of its 2 frame(s) decodes with inpipe.dbc"),
    (bytes(range(256)) * 8, ".blf", "not a readable blf log"),
    (b"not gzip", ".log.gz", "not a readable log"),
    (b"x", ".txt", "log suffix must be one of"),
])
def test_decode_bad_logs_one_line(tmp_path, capsys, content, suffix, needle):
    log = tmp_path / f"bad{suffix}"
    log.write_bytes(content)
    assert main(["decode", str(log)]) == 1
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1


def test_decode_foreign_log_is_one_line_not_one_per_frame(tmp_path, capsys):
    log = tmp_path / "other.log"
    log.write_text("".join(f"({k}.0) can0 123#01\n" for k in range(3000)))
    assert main(["decode", str(log)]) == 1
    out = capsys.readouterr()
    assert out.out == "" and out.err.count("\n") == 1
    assert "none of its 3000 frame(s)" in out.err


def test_decode_missing_file_one_line(tmp_path, capsys):
    assert main(["decode", str(tmp_path / "nope.log")]) == 1
    assert capsys.readouterr().err.count("\n") == 1


def test_decode_into_a_closed_pipe_exits_quietly(codec, tmp_path, capsys, monkeypatch):
    """``inpipe decode run.log | head``: the reader goes away; exit 0, no message."""
    log = tmp_path / "run.log"
    write_log(log, frames(codec, 2000))
    read_end, write_end = os.pipe()
    os.close(read_end)
    closed = io.TextIOWrapper(io.FileIO(write_end, "w"), write_through=True)
    monkeypatch.setattr("sys.stdout", closed)
    assert main(["decode", str(log)]) == 0
    monkeypatch.undo()
    assert capsys.readouterr().err == ""
