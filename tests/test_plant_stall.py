"""A stalled wall-clock plant (SIGSTOP/SIGCONT, a GC pause, a swapped page) catches up
its physics but does not send the missed cycles' frames in a burst: they are lost, their
alive counters stepped, so the receivers see a gap of lost frames and the time that
passed (docs/interrupted-runs.md, "A plant stall"). On a fake clock (no wall time), and
once as a stopped process on udp_multicast (realtime, loose)."""

from __future__ import annotations

import itertools
from typing import Any

import can
import pytest

from dbc import load_codec
from hil.analysis.logfiles import read_frames
from hil.runners.safestop import CycleEnd
from hil.runners.wallclock import FreeRunningPlant
from hil.scenario import Scenario, make_plant_node, prepare_run
from tests.helpers import SHORT
from tests.multicast import run_three

STALL_AT_S = 1.0
STALL_S = 0.3
CYCLES = 100  # 2 s


class StallingClock:
    """Fake monotonic time; the bus's waits move it, and once past ``STALL_AT_S`` it
    jumps ``STALL_S`` at once (the process was stopped)."""

    def __init__(self) -> None:
        self.t = 100.0
        self.stalled = False

    def now(self) -> float:
        return self.t

    def wait(self, seconds: float) -> None:
        self.t += seconds
        if not self.stalled and self.t > 100.0 + STALL_AT_S:
            self.stalled = True
            self.t += STALL_S


class SendOnlyBus:
    """The plant's bus: keeps what is sent (with the fake time), receives nothing."""

    def __init__(self, clock: StallingClock) -> None:
        self.clock = clock
        self.sent: list[tuple[float, can.Message]] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append((self.clock.t, msg))

    def recv(self, timeout: float | None = None) -> None:
        self.clock.wait(timeout or 0.0)
        return None


@pytest.fixture(scope="module")
def stalled() -> dict[str, Any]:
    scenario = Scenario(network=SHORT, seed=1, clock="wall")
    setup = prepare_run(scenario, None, None)
    clock = StallingClock()
    bus = SendOnlyBus(clock)
    node = make_plant_node(setup, scenario, bus)  # type: ignore[arg-type]
    free = FreeRunningPlant(node, clock, power_stage_timeout_s=0.1, spin_s=0.0)
    outcome = free.run(CycleEnd(setup.plant, setup.limits.travel_mm, None),
                       lambda now: False, CYCLES)
    return {"outcome": outcome, "free": free, "bus": bus, "setup": setup, "clock": clock}


def _encoder_frames(stalled: dict[str, Any]) -> list[tuple[float, int]]:
    """(send time, alive counter) of every PLANT_MotorEncoder sent."""
    codec = stalled["setup"].codec
    frame_id = codec.info("PLANT_MotorEncoder").frame_id
    return [(t, int(codec.decode(m).counter)) for t, m in stalled["bus"].sent
            if m.arbitration_id == frame_id]


def test_the_physics_catches_up_the_stall(stalled):
    assert stalled["outcome"] == "timeout"  # ran its CYCLES
    assert stalled["clock"].stalled
    # simulated time stayed wall time: the stall's ticks were integrated
    assert stalled["setup"].plant.time_s == pytest.approx(CYCLES * 0.02)


def test_no_burst_of_old_frames_after_a_stall(stalled):
    frames = _encoder_frames(stalled)
    gaps = [b[0] - a[0] for a, b in itertools.pairwise(frames)]
    assert min(gaps) > 0.01  # never two cycles' frames back to back (a burst)
    assert max(gaps) == pytest.approx(STALL_S + 0.02, abs=0.021)  # one gap: the stall
    lost = stalled["free"].lost_cycles
    assert 10 <= lost <= 16  # the cycles that fell due during the 0.3 s
    assert len(frames) == CYCLES - lost


def test_the_lost_frames_step_the_alive_counter(stalled):
    """After the gap the counter has moved by the frames the stall lost, as after frames
    lost on a bus: a receiver judges the gap by the time that passed."""
    frames = _encoder_frames(stalled)
    k = max(range(1, len(frames)), key=lambda i: frames[i][0] - frames[i - 1][0])
    ahead = (frames[k][1] - frames[k - 1][1]) % 15
    assert ahead == (stalled["free"].lost_cycles + 1) % 15
    assert all((b[1] - a[1]) % 15 == 1 for a, b in itertools.pairwise(frames[:k]))


@pytest.mark.realtime
@pytest.mark.slow
def test_sigstop_of_the_plant_process_sends_no_burst(multicast, quiet_background, tmp_path):
    """The plant as a process on udp_multicast, stopped 0.3 s (SIGSTOP/SIGCONT) while it
    records: its log shows the gap, and never three encoder frames within 10 ms (before,
    the 15 cycles of the stall went out at once)."""
    event = ('until [ -s "$out/p.log.partial" ]; do sleep 0.05; done\n'
             "sleep 2; kill -STOP $plant; sleep 0.3; kill -CONT $plant\n")
    run_three(tmp_path, ["--network", str(SHORT), "--clock", "wall"],
              ["-q", "--log", str(tmp_path / "p.log")], event)
    codec = load_codec()
    frame_id = codec.info("PLANT_MotorEncoder").frame_id
    stamps = [m.timestamp for m in read_frames(tmp_path / "p.log")
              if m.arbitration_id == frame_id]
    assert max(b - a for a, b in itertools.pairwise(stamps)) > 0.25  # the stall
    assert all(c - a > 0.01 for a, c in zip(stamps, stamps[2:], strict=False))
