"""The wall-clock side: deadlines, the own-frame filter, free-running runs (loose)."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import can
import pytest

from dbc import E2EState, load_codec
from hil.analysis.logfiles import LOG_EPOCH_S
from hil.buses import OwnFrameFilter, fresh_virtual_channel, open_bus, own_ids
from hil.cli import main
from hil.runners.drivers import Deadlines, WallClockDriver, realtime_scheduling
from hil.runners.wallclock import CommandTiming
from tests.fakes import Driver
from tests.helpers import ROOT, SHORT, TINY

#: The firmware's control period: FW_MotorCommand's cycle time in the DBC.
PERIOD_S = load_codec().info("FW_MotorCommand").cycle_time_s or 0.0


class FakeClock:
    def __init__(self) -> None:
        self.t = 10.0

    def now(self) -> float:
        return self.t


class SleepingBus:
    """Nothing to receive; a recv with a timeout lets that much fake time pass."""

    def __init__(self, clock: FakeClock) -> None:
        self.clock = clock

    def send(self, msg, timeout=None):
        pass

    def recv(self, timeout=None):
        self.clock.t += timeout or 0.0
        return None


def test_deadlines_are_absolute_and_count_overruns():
    clock = FakeClock()
    dl = Deadlines(0.02, clock, spin_s=0.0)
    bus = SleepingBus(clock)
    starts = []
    for k in range(100):
        starts.append(dl.serve(bus, lambda m, a: None))
        clock.t += 0.045 if k == 50 else 0.003  # the work; one period overruns
    assert starts[:51] == pytest.approx([10.0 + 0.02 * k for k in range(51)])
    assert dl.stats.overruns == 1 and dl.stats.skipped == 1  # 11.02 skipped
    assert starts[51] == pytest.approx(11.04)
    assert starts[-1] == pytest.approx(10.0 + 0.02 * 100)  # no drift after the overrun


def test_own_frames_are_dropped(codec):
    channel = fresh_virtual_channel()
    inner = open_bus("virtual", channel, receive_own_messages=True)
    other = open_bus("virtual", channel)
    bus = OwnFrameFilter(inner, own_ids(codec, "HOST"))
    try:
        bus.send(codec.message("HOST_Command", {"Request": 0, "TargetSpeed": 0.0,
                                                "ArmToken": 0}, E2EState()))
        other.send(can.Message(arbitration_id=0x200, data=bytes(5), is_extended_id=False))
        got = bus.recv(timeout=1.0)
        assert got is not None and got.arbitration_id == 0x200
        assert bus.recv(timeout=0.05) is None and bus.dropped == 1
    finally:
        bus.shutdown()
        other.shutdown()


def test_another_senders_frame_with_an_own_id_is_passed_on(codec):
    """Only the bytes this node sent are its echo: another host's HOST_Command (here
    the same bytes again, then a different one) reaches the node."""
    channel = fresh_virtual_channel()
    inner = open_bus("virtual", channel, receive_own_messages=True)
    other = open_bus("virtual", channel)
    bus = OwnFrameFilter(inner, own_ids(codec, "HOST"))
    mine = codec.message("HOST_Command", {"Request": 0, "TargetSpeed": 0.0,
                                          "ArmToken": 0}, E2EState())
    theirs = codec.message("HOST_Command", {"Request": 0, "TargetSpeed": 50.0,
                                            "ArmToken": 0}, E2EState())
    try:
        bus.send(mine)
        other.send(mine)  # a second host that happens to send the same bytes
        other.send(theirs)
        got = [bus.recv(timeout=1.0), bus.recv(timeout=1.0)]
        assert [bytes(m.data) for m in got if m is not None] == [bytes(mine.data),
                                                                 bytes(theirs.data)]
        assert bus.recv(timeout=0.05) is None
        assert bus.dropped == 1 and bus.foreign == 2
    finally:
        bus.shutdown()
        other.shutdown()


def test_command_timing_latency_and_missed_periods():
    timing = CommandTiming(0.02)
    timing.sensors_sent(0.0)
    timing.command(0.003)
    timing.command(0.004)  # a second command in the period: no new latency
    timing.sensors_sent(0.02)
    timing.sensors_sent(0.04)  # the period from 0.02 had no command
    timing.command(0.0425)
    assert timing.latencies_s == pytest.approx([0.003, 0.0025])
    assert timing.missed == 1


def test_wall_clock_options_are_checked(capsys):
    assert main(["run", "--clock", "wall", "--interface", "socketcan", "--channel", "vcan0",
                 "--allow-transmit"]) == 1
    assert "virtual bus" in capsys.readouterr().err
    assert main(["run", "--clock", "wall", "--faults", "drop5-flip1"]) == 1
    assert "lockstep only" in capsys.readouterr().err


def _realtime_allowed() -> bool:
    """Whether this machine grants SCHED_FIFO (probed on a throwaway thread): on a
    loaded machine normal scheduling stalls a Python process for longer than the
    firmware's 100 ms host timeout."""
    out: list[bool] = []
    probe = threading.Thread(target=lambda: out.append(realtime_scheduling().realtime))
    probe.start()
    probe.join()
    return out == [True]


needs_realtime = pytest.mark.skipif(not _realtime_allowed(),
                                    reason="SCHED_FIFO not permitted here")

_WALL_RUN = """
import json, sys
from pathlib import Path
from hil.runners.wallclock import run_wall
from hil.scenario import Scenario
log = Path(sys.argv[2]) if len(sys.argv) > 2 else None
print(json.dumps(run_wall(Scenario(**json.loads(sys.argv[1])), log_path=log).report.to_json()))
"""


def _wall_run(scenario: dict[str, Any], log: Path | None = None) -> dict[str, Any]:
    """A wall-clock run in a fresh interpreter: its threads then share the interpreter
    lock with nothing the suite left behind (the studies' Dask client threads); the
    report as JSON."""
    argv = [sys.executable, "-c", _WALL_RUN, json.dumps(scenario)]
    out = subprocess.run(argv + ([str(log)] if log is not None else []), capture_output=True,
                         text=True, cwd=ROOT, timeout=300, check=True)
    report: dict[str, Any] = json.loads(out.stdout)
    return report


@pytest.mark.slow
@pytest.mark.realtime
@needs_realtime
def test_wall_run_completes_without_sync(tmp_path, quiet_background):
    """On the short network (about 13 s of real time: long enough steady windows that
    one stall of a loaded machine does not decide the section means): a command every
    period, the log in time order from the run's start."""
    log = tmp_path / "wall.log"
    report = _wall_run({"network": str(SHORT), "clock": "wall"}, log)
    assert report["outcome"] == "completed"
    assert "SIM_Sync" not in report["bus"]["by_message"]
    rt = report["realtime"]
    periods = report["sim_time_s"] / PERIOD_S
    assert rt["sim_sync_frames"] == 0 and rt["commands"] >= 0.9 * periods
    assert set(rt["command_latency_ms"]) == {"median", "p99", "max"}
    assert rt["realtime_scheduling"] is True
    stamps = [float(line.split(")")[0][1:]) - LOG_EPOCH_S  # the logs' fixed start epoch
              for line in log.read_text().splitlines()]
    inversions = sum(1 for a, b in itertools.pairwise(stamps) if b < a)
    assert inversions <= len(stamps) // 100  # in time order, bar frames held up in transit
    assert stamps[-1] == pytest.approx(report["sim_time_s"], abs=1.0)  # from the start
    assert report["sections"]
    for row in report["sections"]:
        if row["steady"]:
            assert row["ape_percent"] < 1.0
    # the estimator on the firmware's own clock: as in lockstep, valid and close
    est = report["estimation"]
    assert min(est["slip_valid_fraction"].values()) > 0.9
    assert abs(est["distance_error_percent"]) < 0.5
    assert est["segment_correct_percent"] > 95.0


@pytest.mark.slow
@pytest.mark.realtime
@needs_realtime
def test_robot_frames_only(quiet_background):
    report = _wall_run({"network": str(TINY), "clock": "wall", "robot_frames_only": True})
    assert report["outcome"] == "completed"
    assert not any(name.startswith("SIM_") for name in report["bus"]["by_message"])
    periods = report["sim_time_s"] / PERIOD_S
    assert report["bus"]["by_message"]["FW_SlipEstimate"] >= 0.9 * periods  # it ran
    assert report["traverse_start_s"] > 3.0  # armed, calibrated, then drove
    assert report["sections"] == [] and "sections" in report["needs_truth"]
    speeds = report["encoder_track_speeds"]["mean_track_speed_mm_s"]
    assert all(40.0 < v < 60.0 for v in speeds.values())
    assert "needs_truth" in report["estimation"]


def test_phase_lock_follows_jitter_slowly_and_a_new_phase_at_once(codec):
    """The control step locks 2 ms after the motor encoder's arrival: a frame's jitter
    moves it by at most the slew; a sender that starts over on another phase (three
    frames in a row off by more than the relock limit) is followed at once."""
    clock = FakeClock()
    driver = WallClockDriver(Driver(codec).fw, SleepingBus(clock), clock=clock)
    cfg = driver.config
    lock = driver._lock_phase  # the arrival of a PLANT_MotorEncoder frame

    def phase() -> float:
        return (driver.deadlines.deadline - cfg.phase_offset_s) % PERIOD_S

    lock(10.0053)
    assert phase() == pytest.approx(0.0053)
    lock(10.0253 + 0.0005)  # 0.5 ms of jitter: a tenth of it, within the slew
    assert phase() == pytest.approx(0.0053 + 0.00005)
    lock(10.0453 + 0.0015)  # 1.5 ms: limited to the slew
    assert phase() == pytest.approx(0.0053 + 0.00005 + cfg.phase_slew_s)
    lock(10.0653)  # back on phase
    assert phase() == pytest.approx(0.00545 - 0.000015)
    for k in range(3):  # the sender starts over 7 ms later
        assert driver.relocks == 0
        lock(10.0853 + 0.007 + k * PERIOD_S)
    assert phase() == pytest.approx(0.0123, abs=1e-4)
    assert driver.relocks == 1
    for k, late in enumerate((0.004, -0.006, 0.005, -0.003, 0.007)):  # a stalling machine
        lock(10.1453 + 0.007 + k * PERIOD_S + late)
    assert driver.relocks == 1  # scattered errors: slewed, never re-locked
    assert phase() == pytest.approx(0.0123, abs=6 * cfg.phase_slew_s)
