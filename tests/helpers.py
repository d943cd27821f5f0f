"""Helpers shared by the test modules (test modules never import from each other or
from conftest): data paths, the in-process CLI, a bus drain, the E2E reference CRC, the
report's typed estimation section."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import can
import pytest

from hil.analysis.reports import EstimationFigures, RunReport
from hil.cli import main

DATA = Path(__file__).with_name("data")
ROOT = Path(__file__).resolve().parents[1]
SHORT = DATA / "short.toml"
#: One straight, the least a run can use: for tests of the wiring, not of the pipe.
TINY = DATA / "tiny.toml"


def cli(argv: Sequence[str]) -> int:
    """``inpipe ARGV`` in this process: its exit status, also for argparse's own errors
    (which leave through SystemExit)."""
    try:
        return main(list(argv))
    except SystemExit as done:
        return done.code if isinstance(done.code, int) else 1


def one_line_error(capsys: pytest.CaptureFixture[str], argv: Sequence[str],
                   code: int = 1) -> str:
    """Run ``inpipe ARGV`` in process; it must exit with ``code`` and say why on exactly
    one stderr line, without a traceback. Returns what it wrote to stderr."""
    status = cli(argv)
    err = capsys.readouterr().err
    assert status == code, err
    assert "Traceback" not in err
    assert err.count("\n") == 1, err
    return err


def drain(bus: can.BusABC) -> list[can.Message]:
    """Every frame waiting on ``bus`` now."""
    out = []
    while (m := bus.recv(timeout=0.0)) is not None:
        out.append(m)
    return out


class NullSink:
    """A recorder sink that keeps nothing."""

    def on_frame(self, msg: Any, decoded: Any) -> None:
        pass


def crc8(data: bytes, poly: int, init: int, xor_out: int) -> int:
    """Plain MSB-first CRC-8 with the given parameters (the reference of the docs)."""
    crc = init
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ xor_out


def documented_crc(data_id: int, payload: bytes) -> int:
    """docs/e2e-profile1.md: poly 0x1D, init 0x00, no final XOR, over
    [data ID low byte, data ID high byte, payload bytes 1..n-1]."""
    return crc8(bytes([data_id & 0xFF, data_id >> 8]) + payload[1:], 0x1D, 0x00, 0x00)


def estimation_figures(report: RunReport) -> EstimationFigures:
    """The report's estimation section of a run with truth frames (typed)."""
    est = report.estimation
    assert isinstance(est, EstimationFigures), est
    return est
