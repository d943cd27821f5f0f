"""The three nodes as separate processes on one CAN bus (``inpipe plant|firmware|host``).

Lockstep across processes: the plant owns the clock. After SIM_Sync of cycle k its
barrier (:meth:`PlantNode.wait_command`) waits, with a wall-clock timeout, for the
FW_MotorCommand of cycle k and, on the cycles where the host's command is due (from the
DBC), for the HOST_Command; it then records the cycle's frames in the canonical order
(host's first, then the firmware's), so the log and the report are byte for byte those
of the single-process ``inpipe run`` with the same seed (except the wall-clock entries
``wall_time_s``, ``real_time_factor`` and, with ``--realtime``, ``realtime``).

Start the firmware and the host first: each prints ``... listening on ...`` once its
bus is open; frames sent before a node listens are lost to it.

Ends and exit statuses:

* plant: 0 when the traverse completed, 3 for another outcome (``timeout``, or
  ``safe_stop`` once the firmware's heartbeat has shown FAULT for 2 s of simulated
  time). A missing motor command (dead firmware) brakes the plant and ends the run with
  outcome ``failed``: the report is still written, one error line, exit status 1. A
  missing host command (dead host) is noted once and the run goes on without the host.
* firmware and host: they end when SIM_Sync has been silent for ``--idle-timeout`` wall
  seconds, with one line on stderr. The plant sends nothing special at the end, so a
  finished run and a dead plant look the same to them: the firmware, if it was active,
  latches SYNC_TIMEOUT and sends a BRAKE motor command in both cases. Exit status 0 then
  (the plant's status tells how the run went), except the firmware exits 4 if it had
  latched any other fault (e.g. HOST_TIMEOUT after the host died). Both exit 1 with an
  error line if no SIM_Sync arrives within ``--start-timeout``. A host that sees another
  host's HOST_Command on the bus sends nothing more and exits 5 with one error line.
"""

from __future__ import annotations

import logging
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import can

from dbc import Codec
from firmware_model import Firmware
from firmware_model.firmware import Fault
from hil.analysis.report import build_report
from hil.analysis.reports import PacedLockstepFigures, Percentiles, RunReport
from hil.nodes import HostNode
from hil.runners.drivers import LockstepDriver, MonotonicClock, SyncConfig
from hil.runners.safestop import CycleEnd, FirmwareWatch, safety_figures
from hil.scenario import (
    FirmwareOutcome,
    Progress,
    Scenario,
    make_plant_node,
    prepare_run,
)
from inpipe.errors import WaitTimeoutError
from sim_plant import DriveInput

Say = Callable[[str], None]

_log = logging.getLogger(__name__)

@dataclass(frozen=True)
class PlantTimeouts:
    """Wall-clock waits of the plant's barrier."""

    firmware_s: float = 2.0
    host_s: float = 2.0


@dataclass
class _Pacer:
    """Real-time pacing: cycle k starts at t0 + k * period on the monotonic clock."""

    period_s: float
    t0: float = 0.0
    starts: list[float] = field(default_factory=list)
    misses: int = 0

    def wait_start(self, cycle: int) -> None:
        now = time.monotonic()
        if cycle == 0:
            self.t0 = now
        else:
            due = self.t0 + cycle * self.period_s
            if due > now:
                time.sleep(due - now)
        self.starts.append(time.monotonic())

    def end_cycle(self, cycle: int) -> None:
        if time.monotonic() > self.t0 + (cycle + 1) * self.period_s:
            self.misses += 1

    def summary(self) -> PacedLockstepFigures:
        jitter = sorted(abs(b - a - self.period_s) * 1000.0
                        for a, b in zip(self.starts, self.starts[1:], strict=False))
        p99 = jitter[min(len(jitter) - 1, int(0.99 * len(jitter)))] if jitter else 0.0
        return PacedLockstepFigures(
            period_ms=round(self.period_s * 1000.0, 3),
            cycles=len(self.starts),
            period_jitter_ms=Percentiles(
                median=round(statistics.median(jitter), 3) if jitter else 0.0,
                p99=round(p99, 3),
                max=round(jitter[-1], 3) if jitter else 0.0),
            deadline_misses=self.misses,
        )


def run_plant(scenario: Scenario, bus: can.BusABC, *, log_path: Path | None = None,
              codec: Codec | None = None, timeouts: PlantTimeouts = PlantTimeouts(),
              realtime: bool = False, progress: Progress | None = None,
              say: Say | None = None, stop: Callable[[], bool] | None = None) -> RunReport:
    """The plant node of a multi-process run on ``bus``; returns the report. ``stop()``
    true before a cycle ends the run there with outcome ``interrupted``."""
    say = say or _log.warning
    setup = prepare_run(scenario, codec, log_path)
    watch = FirmwareWatch(setup.codec)
    setup.recorder.sinks.append(watch)
    plant = setup.plant
    pacer = _Pacer(setup.period) if realtime else None
    travel, max_cycles = setup.limits.travel_mm, setup.limits.max_cycles
    ends = CycleEnd(plant, travel, progress,
                    mission=None if scenario.mission is None else watch)
    outcome, error = "timeout", None
    host_alive = True
    wall0 = time.perf_counter()
    with setup.recorder.recording():
        node = make_plant_node(setup, scenario, bus)
        for _ in range(max_cycles):
            if stop is not None and stop():
                outcome = "interrupted"
                break
            cycle = node.cycle
            watch.cycle_time_s = node.time_s
            if pacer is not None:
                pacer.wait_start(cycle)
            node.send_cycle()
            try:
                if not node.wait_command(timeouts.firmware_s,
                                         timeouts.host_s if host_alive else None):
                    host_alive = False
                    say(f"no HOST_Command for cycle {cycle} within {timeouts.host_s:g} s; "
                        "going on without the host")
            except WaitTimeoutError as err:
                node.drive = DriveInput(brake=True)
                outcome, error = "failed", f"{err}; braked and ended the run"
                break
            if pacer is not None:
                pacer.end_cycle(cycle)
            end = ends.close(node, watch.safe_stopped)
            if end is not None:
                outcome = end
                break
    setup.recorder.close()
    wall = time.perf_counter() - wall0
    firmware: FirmwareOutcome = watch
    return build_report(scenario, setup, outcome, watch.first_command_s, firmware, wall,
                        safety=safety_figures(ends), error=error,
                        realtime=None if pacer is None else pacer.summary())


@dataclass(frozen=True)
class ServeTimeouts:
    """Wall-clock limits of a serving node: the first SIM_Sync, then SYNC silence."""

    start_s: float = 30.0
    idle_s: float = 1.0


def _no_sync(start_s: float) -> WaitTimeoutError:
    return WaitTimeoutError(f"no SIM_Sync within {start_s:g} s; is the plant running?")


def serve_firmware(firmware: Firmware, bus: can.BusABC, *,
                   timeouts: ServeTimeouts = ServeTimeouts(),
                   say: Say | None = None) -> int:
    """Serve the firmware on ``bus`` until SIM_Sync stops; returns the exit status."""
    say = say or _log.warning
    clock = MonotonicClock()
    driver = LockstepDriver(firmware, bus, sync=SyncConfig(timeout_s=timeouts.idle_s),
                            watch_clock=clock)
    started = clock.now()
    while True:
        msg = bus.recv(timeout=min(0.05, timeouts.idle_s / 4))
        if msg is not None:
            driver.handle(msg)
        now = clock.now()
        driver.check_timeouts(now)
        last = driver.sync.last_wall
        if last is None:
            if now - started > timeouts.start_s:
                raise _no_sync(timeouts.start_s)
            continue
        if now - last > timeouts.idle_s:
            if firmware.fault in (Fault.NONE, Fault.SYNC_TIMEOUT):
                say(f"run over: SIM_Sync silent for {timeouts.idle_s:g} s after cycle "
                    f"{firmware.cycle} (the plant ended the run), motor braked, "
                    f"{firmware.steps} control steps; exiting")
                return 0
            say(f"SIM_Sync silent for {timeouts.idle_s:g} s after cycle {firmware.cycle}; "
                f"the firmware had latched fault {firmware.fault.value} during the run "
                f"(state {firmware.state.value}), {firmware.steps} control steps; exiting")
            return 4


def serve_host(host: HostNode, bus: can.BusABC, *, timeouts: ServeTimeouts = ServeTimeouts(),
               say: Say | None = None) -> int:
    """Serve the host on ``bus`` until SIM_Sync stops; returns the exit status."""
    say = say or _log.warning
    sync_id = host.codec.info("SIM_Sync").frame_id
    started = time.monotonic()
    last: float | None = None
    syncs = 0
    while True:
        msg = bus.recv(timeout=min(0.05, timeouts.idle_s / 4))
        now = time.monotonic()
        if msg is not None:
            host.handle(msg)
            if msg.arbitration_id == sync_id:
                last, syncs = now, syncs + 1
        if host.done:
            say(f"error: {host.conflict}; sent DISARM for 1 s and stopped after {syncs} "
                "SYNCs")
            return 5
        if last is None:
            if now - started > timeouts.start_s:
                raise _no_sync(timeouts.start_s)
        elif now - last > timeouts.idle_s:
            say(f"SIM_Sync silent for {timeouts.idle_s:g} s after {syncs} SYNCs; "
                f"firmware last seen {host.fw_state or 'never'}; exiting")
            return 0
