"""``inpipe decode LOG``: good lines decoded, bad lines reported by number, goes on."""

from __future__ import annotations

import can

from dbc import E2EState
from tests.test_cli import inpipe


def write_log(codec, path, n=5):
    writer = can.Logger(str(path))
    e2e = E2EState()
    for k in range(n):
        msg = codec.message("PLANT_MotorEncoder", {"ShaftCount": k, "MotorCurrent": 0.5,
                                                   "SupplyVoltage": 24.0}, e2e, timestamp=k)
        msg.channel = "inpipe"
        writer.on_message_received(msg)
    writer.stop()


def test_decode_good_log(codec, tmp_path):
    log = tmp_path / "run.log"
    write_log(codec, log)
    out = inpipe("decode", str(log))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) == 5 and "PLANT_MotorEncoder" in lines[0] and "ShaftCount=4" in lines[4]


def test_decode_reports_bad_lines_and_goes_on(codec, tmp_path):
    log = tmp_path / "run.log"
    write_log(codec, log)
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
    out = inpipe("decode", str(log))
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert len(out.stdout.splitlines()) == 4
    err = out.stderr.splitlines()
    assert any(f"{log}:2:" in e for e in err)
    assert any(f"{log}:4:" in e for e in err)
    assert any(f"{log}:5:" in e and "CRC" in e for e in err)
    assert any(f"{log}:8:" in e and "unknown frame ID" in e for e in err)
    assert err[-1].endswith(f"4 bad line(s) in {log}")


def test_decode_missing_file_one_line(tmp_path):
    out = inpipe("decode", str(tmp_path / "nope.log"))
    assert out.returncode == 1 and out.stderr.count("\n") == 1
    out = inpipe("decode", str(tmp_path / "x.asc"))
    assert out.returncode == 1 and "only candump .log" in out.stderr
