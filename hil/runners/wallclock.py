"""Free-running nodes on the wall clock (``--clock wall``): nobody waits for anybody.

- :class:`FreeRunningPlant`: integrates the physics in real time, in ticks of a quarter
  control period (absolute deadlines; a late tick is caught up, so simulated time stays
  wall time; the frames of a cycle caught up more than a period late are lost, not sent
  in a burst), sends each sensor frame at its DBC cycle time and no SIM_Sync, applies the
  latest valid motor command (zero-order hold) and brakes once the last one is older than
  the power stage's 100 ms. It measures its own loop, the motor commands' period, their
  latency (from the period's first sensor frame to the command that follows it) and the
  periods in which no new command came.
- :func:`run_host`: the host on its own command period (HostNode: the ARM token
  handshake from the heartbeats, then the target speed).
- :func:`run_wall`: the three nodes in one process, each on its own thread, on the
  virtual bus; the log is stamped with wall time from the run's start.

The firmware runs under :class:`hil.drivers.WallClockDriver`. Decisions and figures:
docs/wall-clock.md.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import can

from dbc import Codec
from firmware_model import Firmware
from firmware_model.firmware import Fault
from firmware_model.ports import BusPort, Clock
from hil.analysis.recorder import Recorder
from hil.analysis.report import build_report
from hil.analysis.reports import (
    CommandTimingFigures,
    FirmwareLoopFigures,
    LoopFigures,
    PowerStageBrake,
    RunReport,
    WallClockFigures,
)
from hil.buses import fresh_virtual_channel, open_node_bus, own_ids
from hil.faults.plan import FaultPlan
from hil.mission import mission_of, mission_report
from hil.nodes import HostNode, PlantNode
from hil.runners.drivers import (
    Deadlines,
    MonotonicClock,
    PeriodStats,
    ReceiveTime,
    Scheduling,
    WallClockDriver,
    discard_backlog,
    percentiles_ms,
    realtime_scheduling,
)
from hil.runners.safestop import CycleEnd, FaultWatch, FirmwareWatch, safety_figures
from hil.scenario import (
    Progress,
    RunResult,
    Scenario,
    make_firmware,
    make_host,
    make_plant_node,
    prepare_run,
)
from inpipe.errors import ConfigError, WaitTimeoutError
from sim_plant import DriveInput

#: The plant's integration ticks per control period.
TICKS_PER_PERIOD = 4
#: SCHED_FIFO priorities of the nodes: the firmware above the plant above the host. On
#: a busy machine the firmware's 20 ms deadline is the one that matters for safety (its
#: own stall latches OVERRUN); the simulated plant catches up, and the host's commands
#: are repeated levels (docs/stalls.md).
PRIORITY = {"firmware": 30, "plant": 20, "host": 10}
#: GIL switch interval while the nodes share one process (CPython's default is 5 ms,
#: longer than a node may wait for its turn).
SWITCH_INTERVAL_S = 0.0002


@dataclass
class CommandTiming:
    """The motor commands as the plant sees them; times in seconds from the run's start
    (the log's stamps)."""

    period_s: float
    stamps: list[float] = field(default_factory=list)
    latencies_s: list[float] = field(default_factory=list)
    #: Sensor periods (after the first command) in which no new command arrived.
    missed: int = 0
    #: Power-stage timeouts: (last valid command, brake due, brake applied).
    brakes: list[tuple[float, float, float]] = field(default_factory=list)
    _sensors_s: float | None = None
    _answered = False

    def sensors_sent(self, stamp_s: float) -> None:
        if self.stamps and self._sensors_s is not None and not self._answered:
            self.missed += 1
        self._sensors_s, self._answered = stamp_s, False

    def command(self, stamp_s: float) -> None:
        self.stamps.append(stamp_s)
        if self._sensors_s is not None and not self._answered:
            self.latencies_s.append(stamp_s - self._sensors_s)
            self._answered = True

    def summary(self, drive_refused: int = 0) -> CommandTimingFigures:
        """The figures; ``drive_refused``: the power stage's refused DRIVE commands."""
        periods = [b - a for a, b in zip(self.stamps, self.stamps[1:], strict=False)]
        return CommandTimingFigures(
            command_period_jitter_ms=percentiles_ms(
                [abs(p - self.period_s) for p in periods]),
            command_latency_ms=percentiles_ms(self.latencies_s),
            missed_commands=self.missed,
            commands=len(self.stamps),
            drive_commands_refused=drive_refused,
            power_stage_brakes=tuple(
                PowerStageBrake(last_command_s=round(a, 4), braked_s=round(b, 4),
                                after_ms=round((b - a) * 1000.0, 2), applied_s=round(c, 4))
                for a, b, c in self.brakes),
        )


class FreeRunningPlant:
    """The plant node on the wall clock (see the module docstring)."""

    def __init__(self, node: PlantNode, clock: Clock, *, power_stage_timeout_s: float,
                 ticks_per_period: int = TICKS_PER_PERIOD, spin_s: float = 0.001) -> None:
        substeps = node.plant.params.substeps_per_period
        if substeps % ticks_per_period:
            raise ConfigError(f"parameter substeps_per_period: {substeps} does not divide "
                              f"into the wall clock's {ticks_per_period} ticks per period")
        self.node = node
        self.clock = clock
        self.ticks = ticks_per_period
        self.substeps = substeps // ticks_per_period
        self.tick_s = node.period_s / ticks_per_period
        self.power_stage_timeout_s = power_stage_timeout_s
        self.deadlines = Deadlines(self.tick_s, clock, spin_s=spin_s, catch_up=True)
        self.t0 = self.deadlines.t0
        #: Set once :meth:`run` has started the grid (``t0`` is final from then on).
        self.started = threading.Event()
        self.rx_time = ReceiveTime()
        self.timing = CommandTiming(node.period_s)
        #: Stamp of the last valid motor command (None: none yet).
        self.last_command_s: float | None = None
        #: Stamp of the last frame received from another node.
        self.last_frame_s: float | None = None
        #: Frames that had queued before the loop started (discarded).
        self.backlog = 0
        #: A queued frame read ahead of its tick (see :meth:`_take_queued`).
        self._early: tuple[can.Message, float, float] | None = None
        self._timed_out = False
        #: Cycles whose frames were not sent: caught up more than ``late_send_s`` late.
        self.lost_cycles = 0
        #: A cycle's frames go out only this close to their time; later they are lost.
        self.late_send_s = node.period_s
        self._nowhere: can.BusABC | None = None
        node.sync = False
        node.wall_stamp = self.stamp
        node.recorder.hold()

    def stamp(self) -> float:
        return self.clock.now() - self.t0

    def _on_frame(self, msg: can.Message, arrival: float) -> None:
        node = self.node
        t = self.rx_time(msg, arrival) - self.t0
        msg.timestamp = t
        msg.is_rx = True
        self.last_frame_s = t
        node.recorder.record(msg)
        if node.take_command(msg, t):
            self.last_command_s = t
            self.timing.command(t)

    def _take_queued(self, until_s: float) -> None:
        """Handle the frames that queued while the loop was late (a stalled plant
        process), up to this tick's time by their receive stamps, the rest kept for
        later ticks: the catch-up replays what a power stage that never stopped would
        have seen, commands arriving on time, instead of a watchdog brake at every
        stall of the simulator."""
        while True:
            if self._early is None:
                msg = self.node.bus.recv(timeout=0.0)
                if msg is None:
                    return
                arrival = self.clock.now()
                self._early = (msg, arrival, self.rx_time(msg, arrival) - self.t0)
            msg, arrival, stamp = self._early
            if stamp > until_s:
                return
            self._early = None
            self._on_frame(msg, arrival)

    def announce_end(self, outcome: str, repeats: int = 5, gap_s: float = 0.02) -> None:
        """SIM_RunEnd with ``outcome``, ``repeats`` times ``gap_s`` apart (a lost frame
        loses nothing), each recorded: the other nodes end at once and know the run
        ended rather than the robot going silent."""
        node = self.node
        codes = {v: k for k, v in node.codec.choices("SIM_RunEnd", "Outcome").items()}
        code = codes.get(outcome.upper(), codes["FAILED"])
        for k in range(repeats):
            if k:
                time.sleep(gap_s)
            msg = node.codec.message("SIM_RunEnd", {"Outcome": code})
            msg.timestamp = self.stamp()
            node.bus.send(msg)
            node.recorder.record(msg)

    def _silent(self, now_s: float, silence_s: float, first_s: float | None) -> bool:
        """No valid motor command for ``silence_s`` (before the first one: for
        ``first_s`` when given)."""
        last = self.last_command_s
        if last is None:
            return now_s > (silence_s if first_s is None else first_s)
        return now_s - last > silence_s

    def _power_stage(self, now_s: float) -> DriveInput:
        """The drive for the next tick: the last valid command, or the brake once it is
        older than the power stage's timeout."""
        last = self.last_command_s
        if last is not None and now_s - last <= self.power_stage_timeout_s:
            self._timed_out = False
            return self.node.drive  # braked while tripped, until a BRAKE command
        if last is not None and not self._timed_out:
            self._timed_out = True
            self.timing.brakes.append((last, now_s, max(now_s, self.stamp())))
            self.node.trip()
        return DriveInput(brake=True)

    def _lose_cycle(self) -> None:
        """The cycle's frames, too late to be sent at their time after a stall, are lost:
        made (the alive counters step, so the receivers see lost frames and the time that
        passed) but neither sent nor recorded. Sent late, a burst of old samples arriving
        at once, they drove the firmware's speed control off (docs/interrupted-runs.md)."""
        node = self.node
        if self._nowhere is None:  # a virtual channel of its own: frames sent go nowhere
            self._nowhere = can.Bus(interface="virtual", channel=fresh_virtual_channel())
        bus, recorder = node.bus, node.recorder
        node.bus, node.recorder = self._nowhere, Recorder([], None, node.codec)
        try:
            node.send_cycle()
        finally:
            node.bus, node.recorder = bus, recorder
        self.lost_cycles += 1

    def run(self, ends: CycleEnd, safe_stopped: Callable[[float], bool], max_cycles: int,
            silence_s: float | None = None, stop: Callable[[], bool] | None = None,
            first_command_s: float | None = None) -> str:
        """Run until the traverse ends; returns the outcome. ``silence_s``: end as
        ``failed`` once no valid motor command has come for this long after the first
        (the firmware is gone; the power stage braked long before), or, with
        ``first_command_s``, when the first has not come within that (a firmware
        started at the same moment may take seconds to load on a busy machine).
        ``stop()`` true ends the run as ``interrupted`` (SIGINT/SIGTERM, or the other
        nodes' end in one process)."""
        try:
            return self._loop(ends, safe_stopped, max_cycles, silence_s, stop,
                              first_command_s)
        finally:
            if self._nowhere is not None:
                self._nowhere.shutdown()
                self._nowhere = None

    def _loop(self, ends: CycleEnd, safe_stopped: Callable[[float], bool], max_cycles: int,
              silence_s: float | None, stop: Callable[[], bool] | None,
              first_command_s: float | None) -> str:
        node, plant = self.node, self.node.plant
        pending: list[DriveInput] = []  # ticks to integrate, each with its drive
        tick = 0
        # frames that queued while the node started are not live commands
        self.backlog += discard_backlog(node.bus)
        # the grid from the loop's start, not from set-up (a thread's start and its
        # real-time set-up take tens of milliseconds: no burst of catch-up periods)
        self.deadlines.restart()
        self.t0 = self.deadlines.t0
        self.started.set()
        while True:
            start = self.deadlines.serve(node.bus, self._on_frame, stop)
            if stop is not None and stop():
                return "interrupted"
            now = start - self.t0
            self._take_queued(now)
            # the drive from now to the next tick: zero-order hold of the last command
            pending.append(self._power_stage(now))
            if tick % self.ticks == 0:  # the state at this tick was integrated ahead
                cycle = tick // self.ticks
                outcome = ends.check(safe_stopped, driven=not node.drive.brake) \
                    if cycle > 0 else None
                if outcome is None and cycle >= max_cycles:
                    outcome = "timeout"
                if outcome is None and silence_s is not None and \
                        self._silent(now, silence_s, first_command_s):
                    outcome = "failed"
                if outcome is not None:
                    return outcome
                node.cycle = cycle
                if self.clock.now() - start > self.late_send_s:
                    self._lose_cycle()
                else:
                    node.send_cycle()
                    self.timing.sensors_sent(node.encoder_sent_s)
            else:  # the firmware's step is past: integrate up to the next tick, record
                for drive in pending:
                    plant.step(self.tick_s, drive, self.substeps)
                pending.clear()
                node.recorder.flush(before=now - self.tick_s)
            tick += 1


def run_host(host: HostNode, bus: BusPort, clock: Clock, t0: float,
             stop: Callable[[], bool]) -> PeriodStats:
    """The host on its own command period from ``t0``, until ``stop()``."""
    discard_backlog(bus)  # old heartbeats carry old ARM tokens
    deadlines = Deadlines(host.period_s, clock)
    deadlines.t0 = t0

    def on_frame(msg: can.Message, arrival: float) -> None:
        host.handle(msg)

    while not stop():
        start = deadlines.serve(bus, on_frame, stop)
        if stop():
            break
        host.on_time(start - t0)
    return deadlines.stats


def _host_after_plant(host: HostNode, bus: BusPort, clock: Clock, plant: FreeRunningPlant,
                      stop: Callable[[], bool]) -> PeriodStats:
    """:func:`run_host` on the plant's time grid, once the plant's loop has started."""
    while not plant.started.wait(0.05):
        if stop():
            return PeriodStats(host.period_s)
    return run_host(host, bus, clock, plant.t0, stop)


@contextmanager
def switch_interval(seconds: float) -> Iterator[None]:
    """CPython's GIL switch interval set to ``seconds`` for the block."""
    before = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(before)


class _Node(threading.Thread):
    """A node's loop on its own thread, asking for real-time scheduling first; an
    exception is kept for the caller."""

    def __init__(self, name: str, body: Callable[[], object], realtime: bool) -> None:
        super().__init__(name=name, daemon=True)
        self.body = body
        self.realtime = realtime
        self.scheduling: Scheduling | None = None
        self.error: BaseException | None = None
        self.result: object = None

    def run(self) -> None:
        if self.realtime:
            self.scheduling = realtime_scheduling(PRIORITY[self.name])
        try:
            self.result = self.body()
        except BaseException as err:  # re-raised by the caller
            self.error = err


def realtime_report(plant: FreeRunningPlant, scheduling: list[Scheduling | None],
                    sim_sync_frames: int, *, firmware_loop: FirmwareLoopFigures | None = None,
                    host_loop: LoopFigures | None = None,
                    t0_monotonic_s: float | None = None) -> WallClockFigures:
    """The report's ``realtime`` section: the plant's view of the commands, and the loops
    of the nodes in this process."""
    granted = [s for s in scheduling if s is not None]
    plant_loop = plant.deadlines.stats.summary()
    loops = [loop for loop in (plant_loop, firmware_loop, host_loop) if loop is not None]
    return WallClockFigures(
        commands=plant.timing.summary(plant.node.drive_refused),
        overruns=sum(loop.overruns for loop in loops),
        realtime_scheduling=bool(granted) and len(granted) == len(scheduling) and
        all(s.realtime for s in granted),
        scheduling=tuple(sorted({s.detail for s in granted}) or ["not requested"]),
        sim_sync_frames=sim_sync_frames,
        plant_loop=plant_loop,
        firmware_loop=firmware_loop,
        host_loop=host_loop,
        t0_monotonic_s=t0_monotonic_s,
    )


def _run_threads(threads: list[_Node], done: threading.Event) -> None:
    """Start the nodes (the plant last in the list); when the plant's loop ends, stop the
    others; re-raise the first node's error."""
    with switch_interval(SWITCH_INTERVAL_S):
        for t in threads:
            t.start()
        threads[-1].join()
        done.set()
        for t in threads[:-1]:
            t.join(timeout=10.0)
    for t in threads:
        if t.error is not None:
            raise t.error


def _stop_nodes(threads: list[_Node], done: threading.Event) -> None:
    """End the nodes' loops and wait for them (none records while the log is closed)."""
    done.set()
    for t in threads:
        if t.is_alive():
            t.join(timeout=10.0)


def run_wall(scenario: Scenario, *, log_path: Path | None = None, codec: Codec | None = None,
             progress: Progress | None = None, realtime: bool = True,
             keep_series: bool = False, stop: Callable[[], bool] | None = None) -> RunResult:
    """Run ``scenario`` with the three nodes free-running on the wall clock, each on its
    own thread, on a fresh virtual bus; returns the report (with ``realtime``).
    ``stop()`` true ends the run with outcome ``interrupted``."""
    setup = prepare_run(scenario, codec, log_path, keep_series=keep_series)
    codec, plant = setup.codec, setup.plant
    channel = fresh_virtual_channel()
    # the virtual bus stamps each frame when it is sent: the receivers' arrival times
    buses: list[can.BusABC] = [
        open_node_bus(node, codec, "virtual", channel, receive_own_messages=False,
                      preserve_timestamps=False) for node in ("PLANT", "HOST", "FW")]
    plant_bus, host_bus, fw_bus = buses
    clock = MonotonicClock()
    watch = FaultWatch(FaultPlan("none"))  # the safe-stop rule and the truth figures
    done = threading.Event()
    wall0 = time.perf_counter()
    threads: list[_Node] = []

    def plant_stop() -> bool:
        return done.is_set() or (stop is not None and stop())

    try:
        node = make_plant_node(setup, scenario, plant_bus)
        node.truth_frames = not scenario.robot_frames_only
        host = make_host(setup, scenario, host_bus)
        firmware = make_firmware(scenario, setup.params, setup.network, codec, fw_bus)
        driver = WallClockDriver(firmware, fw_bus, clock=clock)
        free = FreeRunningPlant(node, clock,
                                power_stage_timeout_s=setup.params.power_stage_timeout_s)
        travel, max_cycles = setup.limits.travel_mm, setup.limits.max_cycles
        ends = CycleEnd(plant, travel, progress, mission=mission_of(host))

        def safe_stopped(now: float) -> bool:
            return watch.update(firmware, now, host)

        threads = [
            _Node("firmware", lambda: driver.run(done.is_set), realtime),
            _Node("host", lambda: _host_after_plant(host, host_bus, clock, free, done.is_set),
                  realtime),
            _Node("plant", lambda: free.run(ends, safe_stopped, max_cycles, stop=plant_stop),
                  realtime),
        ]
        _run_threads(threads, done)
    except KeyboardInterrupt:  # a second signal: the nodes stop, what was recorded stays
        _stop_nodes(threads, done)
        setup.recorder.close()
        raise
    except BaseException:
        setup.recorder.abort()
        raise
    finally:
        done.set()
        for bus in buses:
            bus.shutdown()
    setup.recorder.close()
    wall = time.perf_counter() - wall0
    outcome = str(threads[2].result)
    host_stats = threads[1].result
    timing = realtime_report(free, [t.scheduling for t in threads],
                             setup.collector.by_name.get("SIM_Sync", 0),
                             firmware_loop=driver.summary(),
                             host_loop=host_stats.summary()
                             if isinstance(host_stats, PeriodStats) else None)
    report = build_report(scenario, setup, outcome, host.first_command_s, firmware, wall,
                          safety=safety_figures(ends), realtime=timing,
                          mission=mission_report(host))
    return RunResult(report, setup.collector, setup.network, firmware)


# -- the nodes as separate processes ----------------------------------------------------
class ActivityWatch:
    """A bus port that notes when the robot's (the plant's) frames arrive; ``idle()``
    ends a serving node once they have been silent for ``idle_s`` (after a first one,
    which must come within ``start_s``), or at once when the simulated plant has said
    its run ended (SIM_RunEnd: ``run_end`` holds its outcome). Firmware and host keep
    each other's frames coming, so only the robot's count."""

    def __init__(self, bus: BusPort, clock: Clock, start_s: float, idle_s: float,
                 codec: Codec) -> None:
        self.bus = bus
        self.robot_ids = own_ids(codec, "PLANT")
        self.clock = clock
        self.start_s = start_s
        self.idle_s = idle_s
        self.started = clock.now()
        self.last_frame: float | None = None
        self._run_end_id = codec.info("SIM_RunEnd").frame_id
        self._outcomes = codec.choices("SIM_RunEnd", "Outcome")
        #: The plant's outcome from SIM_RunEnd (None: not seen).
        self.run_end: str | None = None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self.bus.recv(timeout)
        if msg is not None and msg.arbitration_id in self.robot_ids:
            self.last_frame = self.clock.now()
            if msg.arbitration_id == self._run_end_id and len(msg.data) >= 1 and \
                    not msg.is_extended_id:
                self.run_end = self._outcomes.get(msg.data[0], f"code {msg.data[0]}")
        return msg

    def ended_text(self) -> str:
        """How the bus's run ended, for a serving node's last line."""
        if self.run_end is not None:
            return f"the plant ended the run ({self.run_end})"
        return f"sensor frames silent for {self.idle_s:g} s"

    def idle(self) -> bool:
        if self.run_end is not None:
            return True
        now = self.clock.now()
        if self.last_frame is None:
            if now - self.started > self.start_s:
                raise WaitTimeoutError(f"no sensor frame on the bus within {self.start_s:g} "
                                       "s; is the plant (or the robot) running?")
            return False
        return now - self.last_frame > self.idle_s


def serve_firmware_wall(firmware: Firmware, bus: BusPort, *, start_s: float, idle_s: float,
                        say: Callable[[str], None], realtime: bool = True) -> int:
    """Serve the firmware on its own clock until the bus has been silent for ``idle_s``;
    returns the exit status (4 when a fault was latched while the bus was alive)."""
    sched = realtime_scheduling(PRIORITY["firmware"]) if realtime else None
    clock = MonotonicClock()
    watch = ActivityWatch(bus, clock, start_s, idle_s, firmware.codec)
    driver = WallClockDriver(firmware, watch, clock=clock)
    driver.run(watch.idle)
    if firmware.brake_for_exit():  # the run ended (or the robot went) while active
        say("left while active: sent BRAKE")
    loop = driver.summary()
    jitter = loop.period_jitter_ms
    say(f"{watch.ended_text()}; state {firmware.state.value}, fault "
        f"{firmware.fault.value}, {firmware.steps} steps; period jitter median "
        f"{jitter.median} p99 {jitter.p99} max {jitter.max} ms, "
        f"{loop.overruns} overruns (worst {loop.worst_late_ms:g} ms late, longest step gap "
        f"{firmware.worst_step_gap_s * 1000.0:.1f} ms), {firmware.counters.backlog} frames "
        f"queued before the loop discarded; "
        f"{'SCHED_FIFO' if sched is not None and sched.realtime else 'normal scheduling'}")
    latched, host_before = driver.fault_latched_s, driver.host_before_fault_s
    if latched is not None and host_before is not None and \
            firmware.fault is Fault.HOST_TIMEOUT:
        say(f"HOST_TIMEOUT latched {latched - host_before:.3f} s after the last host "
            f"command (monotonic {latched:.4f})")
    return _firmware_exit(firmware, driver, say)


def _firmware_exit(firmware: Firmware, driver: WallClockDriver,
                   say: Callable[[str], None]) -> int:
    """The serving firmware's exit status, with its last line: 4 when any fault was
    latched (while the robot was on the bus, by the firmware's own stall, or because
    the robot went silent while the firmware was active: a simulated run's end is
    announced by SIM_RunEnd, a real robot never stops sending), else 0."""
    if firmware.first_fault is None:
        return 0
    later = [f"{r.fault.value} x{r.count}" for r in firmware.fault_memory.values()
             if r.fault is not firmware.first_fault]
    why = firmware.second_sender if firmware.first_fault is Fault.SECOND_SENDER else \
        firmware.last_stale if firmware.first_fault is Fault.STALE_DATA else None
    say(f"exit 4: fault {firmware.first_fault.value} latched during the run"
        + (f" ({why})" if why else "")
        + (f"; later in the fault memory: {', '.join(later)}" if later else "")
        + (f"; the firmware's own loop stalled {firmware.stalls} times, longest step gap "
           f"{firmware.worst_step_gap_s * 1000.0:.0f} ms" if firmware.stalls else ""))
    return 4


#: The exit status of a host that found another host on the bus.
EXIT_SECOND_HOST = 5


def _listen(host: HostNode, bus: BusPort, clock: Clock, seconds: float) -> None:
    """Receive (and hand to the host) for ``seconds`` before its first command: another
    host already on the bus is seen before this one sends anything."""
    discard_backlog(bus)
    end = clock.now() + seconds
    while (left := end - clock.now()) > 0.0 and host.conflict is None:
        msg = bus.recv(timeout=left)
        if msg is not None:
            host.handle(msg)


def serve_host_wall(host: HostNode, bus: BusPort, *, start_s: float, idle_s: float,
                    say: Callable[[str], None], realtime: bool = True) -> int:
    """Serve the host on its own command period until the bus has been silent; it
    listens for two of its periods first and refuses to start, or stops, when another
    host's commands are on the bus (exit status 5)."""
    if realtime:
        realtime_scheduling(PRIORITY["host"])
    clock = MonotonicClock()
    watch = ActivityWatch(bus, clock, start_s, idle_s, host.codec)
    _listen(host, watch, clock, 2.0 * host.period_s)
    stats = PeriodStats(host.period_s)
    if host.conflict is None:
        stats = run_host(host, watch, clock, clock.now(), lambda: host.done or watch.idle())
    if host.conflict is not None:
        say(f"error: {host.conflict}; "
            f"{'refused to start' if not stats.starts else 'sent DISARM for 1 s and stopped'}"
            f" after {len(stats.starts)} periods")
        return EXIT_SECOND_HOST
    say(f"{watch.ended_text()} after {len(stats.starts)} periods; firmware last "
        f"seen {host.fw_state or 'never'}; exiting")
    return 0


def run_plant_wall(scenario: Scenario, bus: can.BusABC, *, log_path: Path | None = None,
                   codec: Codec | None = None, firmware_timeout_s: float = 2.0,
                   start_timeout_s: float = 30.0, progress: Progress | None = None,
                   realtime: bool = True, stop: Callable[[], bool] | None = None
                   ) -> RunReport:
    """The free-running plant node of a multi-process run; returns the report. With no
    valid motor command for ``firmware_timeout_s`` the run ends ``failed`` (the power
    stage braked 100 ms after the last one); the first one may take
    ``start_timeout_s`` (nodes started together: the firmware's start-up); ``stop()``
    true ends it ``interrupted``."""
    sched = realtime_scheduling(PRIORITY["plant"]) if realtime else None
    setup = prepare_run(scenario, codec, log_path)
    watch = FirmwareWatch(setup.codec)
    setup.recorder.sinks.append(watch)
    plant = setup.plant
    travel, max_cycles = setup.limits.travel_mm, setup.limits.max_cycles
    wall0 = time.perf_counter()
    with setup.recorder.recording():
        node = make_plant_node(setup, scenario, bus)
        node.truth_frames = not scenario.robot_frames_only
        free = FreeRunningPlant(node, MonotonicClock(),
                                power_stage_timeout_s=setup.params.power_stage_timeout_s)
        ends = CycleEnd(plant, travel, progress,
                        mission=None if scenario.mission is None else watch)
        outcome = free.run(ends, watch.safe_stopped, max_cycles,
                           silence_s=firmware_timeout_s, stop=stop,
                           first_command_s=start_timeout_s)
        if not scenario.robot_frames_only:
            free.announce_end(outcome)
    setup.recorder.close()
    wall = time.perf_counter() - wall0
    error = None
    if outcome == "failed":
        error = (f"no valid FW_MotorCommand within {start_timeout_s:g} s of the start; is "
                 "the firmware running?") if free.last_command_s is None else (
            f"no valid FW_MotorCommand for {firmware_timeout_s:g} s (the power stage braked "
            "100 ms after the last one); ended the run")
    timing = realtime_report(free, [sched], setup.collector.by_name.get("SIM_Sync", 0),
                             t0_monotonic_s=round(free.t0, 6))
    return build_report(scenario, setup, outcome, watch.first_command_s, watch, wall,
                        error=error, realtime=timing)
