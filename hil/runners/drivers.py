"""The firmware's drivers: they own its time, receive its frames and run its steps.

The firmware model takes time as an argument (``Firmware.handle(msg, now)``,
``Firmware.step(now)``) and knows nothing of how time is made. Two drivers make it:

- :class:`LockstepDriver`: the plant's SIM_Sync is the clock. Frames are handled at the
  time of the last SYNC; each plausible SYNC runs one control step with its SimTime and
  cycle (exactly the lockstep of every ``--clock sim`` run). The SYNC's plausibility
  (SimTime = Cycle x period, the next 1..3 cycles only) and its loss (250 ms of wall time
  by default) are judged here: a lost SYNC latches SYNC_TIMEOUT and brakes at once
  through :meth:`Firmware.brake_now`.
- :class:`WallClockDriver`: the firmware's own control period on the monotonic clock,
  absolute deadlines (a coarse wait in ``recv``, then a short spin), every frame handled
  as it arrives with its receive timestamp as ``now``, the step at its deadline. The
  deadline grid is phase-locked to the input-shaft encoder frames (the step follows the
  sample it uses, docs/wall-clock.md). It measures its own period jitter and overruns.

:func:`realtime_scheduling` asks the OS for SCHED_FIFO and locked memory.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from dbc import Codec
from firmware_model import Firmware
from firmware_model.firmware import Fault
from firmware_model.ports import BusPort, Clock
from hil.analysis.reports import FirmwareLoopFigures, LoopFigures, Percentiles
from inpipe.errors import FrameError


class MonotonicClock:
    """The wall clock of the drivers: ``time.monotonic()``."""

    def now(self) -> float:
        return time.monotonic()


# -- lockstep ---------------------------------------------------------------------------
@dataclass(frozen=True)
class SyncConfig:
    """Plausibility and loss of the (unprotected) SIM_Sync. Times in seconds."""

    #: SIM_Sync is accepted only for the next cycles: at most this far ahead.
    window_cycles: int = 3
    #: A SIM_Sync missing this long on the driver's wall clock means the plant is gone.
    timeout_s: float = 0.25
    #: SimTime must equal Cycle x period to within this (the SimTime resolution is 1e-5 s).
    time_tolerance_s: float = 4e-6

    def __post_init__(self) -> None:
        if self.window_cycles < 1:
            raise ValueError("sync window must be >= 1 cycle")
        if not self.timeout_s > 0.0:
            raise ValueError("sync timeout must be positive")


@dataclass
class SyncCheck:
    """State of the SIM_Sync checks."""

    config: SyncConfig = field(default_factory=SyncConfig)
    rejected: int = 0
    last_cycle: int | None = None
    last_wall: float | None = None

    def accept(self, sim_time: float, cycle: int, period_s: float) -> bool:
        """SimTime = Cycle x period, and the cycle moves forward by 1..``window_cycles``
        (a single flipped bit breaks one or the other; a forged far-ahead cycle is
        refused). A rejected SYNC is counted."""
        ok = math.isfinite(sim_time) and abs(sim_time - cycle * period_s) <= \
            self.config.time_tolerance_s
        last = self.last_cycle
        if ok and last is not None:
            ok = last < cycle <= last + self.config.window_cycles
        if ok:
            self.last_cycle = cycle
        else:
            self.rejected += 1
        return ok

    def seen(self, wall_now: float | None) -> None:
        if wall_now is not None:
            self.last_wall = wall_now

    def lost(self, wall_now: float) -> bool:
        last = self.last_wall
        return last is not None and wall_now - last > self.config.timeout_s


class LockstepDriver:
    """SIM_Sync -> one control step. ``watch_clock`` (a serving loop's monotonic clock)
    is used only to notice a SYNC that stops coming (:meth:`check_timeouts`)."""

    def __init__(self, firmware: Firmware, bus: BusPort, *,
                 sync: SyncConfig | None = None, watch_clock: Clock | None = None) -> None:
        self.firmware = firmware
        self.bus = bus
        self.codec: Codec = firmware.codec
        self.sync = SyncCheck(sync or SyncConfig())
        self.watch_clock = watch_clock
        self.period_s = firmware.config.control_period_s
        self._sync_id = self.codec.info("SIM_Sync").frame_id
        #: Simulated time of the last plausible SYNC (every frame is handled at it).
        self.now = 0.0
        #: Given the SYNC's time, whether the firmware's control task is stalled then
        #: (fault injection): the SYNC is taken as the clock, no step runs.
        self.stalled: Callable[[float], bool] | None = None

    def poll(self) -> int:
        """Handle every frame already waiting on the bus; returns how many."""
        handled = 0
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self.handle(msg)
            handled += 1
        return handled

    def handle(self, msg: can.Message) -> None:
        fw = self.firmware
        fw.handle(msg, self.now)  # a SYNC is bus traffic to the firmware, not its message
        if msg.arbitration_id != self._sync_id or msg.is_error_frame or msg.is_extended_id:
            return
        try:
            d = self.codec.decode(msg)
        except FrameError:
            return  # the firmware counted it as rejected
        sim_time, cycle = float(d.signals["SimTime"]), int(d.signals["Cycle"])
        if not self.sync.accept(sim_time, cycle, self.period_s):
            fw.refuse(msg)
            return
        if fw.on_accept is not None:
            fw.on_accept(msg)
        self.sync.seen(None if self.watch_clock is None else self.watch_clock.now())
        self.now = sim_time
        if self.stalled is not None and self.stalled(sim_time):
            return
        fw.step(sim_time, cycle)

    def check_timeouts(self, wall_now: float) -> None:
        """A SYNC missing beyond the timeout latches SYNC_TIMEOUT and brakes at once
        (without SYNC there is no simulated time to ramp in)."""
        if self.sync.lost(wall_now):
            self.firmware.brake_now(Fault.SYNC_TIMEOUT)


# -- wall clock -------------------------------------------------------------------------
def percentiles_ms(values_s: list[float]) -> Percentiles:
    """Median, p99 and max of ``values_s`` in milliseconds (None: no values)."""
    if not values_s:
        return Percentiles(None, None, None)
    ms = sorted(v * 1000.0 for v in values_s)
    p99 = ms[min(len(ms) - 1, math.ceil(0.99 * len(ms)) - 1)]
    return Percentiles(median=round(statistics.median(ms), 3), p99=round(p99, 3),
                       max=round(ms[-1], 3))


@dataclass
class PeriodStats:
    """Jitter (|actual period - nominal|) and overruns of a periodic loop."""

    period_s: float
    starts: list[float] = field(default_factory=list)
    #: Periods whose work began after the loop's next deadline had already passed.
    overruns: int = 0
    #: Deadlines skipped because the loop was more than a period late.
    skipped: int = 0
    #: The worst lateness of a period's start after its deadline, seconds.
    worst_late_s: float = 0.0

    def jitter_s(self) -> list[float]:
        return [abs(b - a - self.period_s) for a, b in zip(self.starts, self.starts[1:],
                                                            strict=False)]

    def summary(self) -> LoopFigures:
        return LoopFigures(periods=len(self.starts), period_ms=round(self.period_s * 1000.0, 3),
                           period_jitter_ms=percentiles_ms(self.jitter_s()),
                           overruns=self.overruns, skipped=self.skipped,
                           worst_late_ms=round(self.worst_late_s * 1000.0, 3))


class Deadlines:
    """Absolute deadlines ``t0 + k * period`` on a monotonic clock.

    :meth:`serve` receives frames until the next deadline: a coarse wait in ``recv``,
    then, in the last ``spin_s``, a spin that polls the bus and yields the GIL.
    """

    def __init__(self, period_s: float, clock: Clock, *, spin_s: float = 0.001,
                 catch_up: bool = False) -> None:
        if not period_s > 0.0:
            raise ValueError("period must be positive")
        self.period_s = period_s
        self.clock = clock
        self.spin_s = spin_s
        #: Late by more than a period: run the missed deadlines back to back (True,
        #: a plant keeping simulated time equal to wall time) or skip them (False).
        self.catch_up = catch_up
        self.t0 = clock.now()
        self.k = 0
        self.stats = PeriodStats(period_s)

    @property
    def deadline(self) -> float:
        return self.t0 + self.k * self.period_s

    def restart(self) -> None:
        """The grid from now: deadline 0 is the present."""
        self.t0 = self.clock.now()
        self.k = 0

    def shift(self, seconds: float) -> None:
        """Move the whole grid (phase locking)."""
        self.t0 += seconds

    def serve(self, bus: BusPort, on_frame: Callable[[can.Message, float], None],
              stop: Callable[[], bool] | None = None) -> float:
        """Hand every frame arriving before the next deadline to ``on_frame(msg,
        arrival)``; returns the deadline that has come (the period's work starts now,
        at or after it) and advances to the next one."""
        clock = self.clock
        first = True
        while True:
            now = clock.now()
            left = self.deadline - now
            if left <= 0.0:
                # late on entry, or more than a period late after a wait (the process
                # was stopped inside it): an overrun
                if (first or -left >= self.period_s) and self.k > 0:
                    self.stats.overruns += 1
                    self.stats.worst_late_s = max(self.stats.worst_late_s, -left)
                    if not self.catch_up:  # start at the latest deadline passed
                        skip = math.floor(-left / self.period_s)
                        self.k += skip
                        self.stats.skipped += skip
                break
            first = False
            if stop is not None and stop():
                break
            msg = bus.recv(timeout=left - self.spin_s if left > self.spin_s else 0.0)
            if msg is not None:
                on_frame(msg, clock.now())
            elif left <= self.spin_s:
                time.sleep(0)  # spin, letting other threads run
        start = clock.now()
        self.stats.starts.append(start)
        due = self.deadline
        self.k += 1
        return due


#: At most this many queued frames are discarded at a loop's start (a bus that keeps
#: delivering faster than they can be read is not a backlog but traffic).
MAX_BACKLOG_FRAMES = 100_000


def discard_backlog(bus: BusPort) -> int:
    """Read and drop every frame already queued on ``bus``; returns how many. A node
    calls it as its loop starts: frames that queued while it was starting up (imports,
    real-time set-up, a loaded machine) are history, not live traffic, and judging them
    as live (a burst, old ARM tokens, counters far behind their time) would latch
    faults that nobody caused."""
    dropped = 0
    while dropped < MAX_BACKLOG_FRAMES and bus.recv(timeout=0.0) is not None:
        dropped += 1
    return dropped


class ReceiveTime:
    """A frame's receive time on the monotonic clock, from the interface's timestamp
    (wall-clock epoch seconds: socketcan's and udp_multicast's kernel stamps, the virtual
    bus's send time) where it is plausible, else the time the driver got it."""

    #: A stamp older than this when the frame is handled is not believed.
    MAX_AGE_S = 1.0

    def __init__(self) -> None:
        self.offset_s = time.time() - time.monotonic()

    def __call__(self, msg: can.Message, arrival: float) -> float:
        stamp = msg.timestamp - self.offset_s
        if math.isfinite(stamp) and arrival - self.MAX_AGE_S <= stamp <= arrival + 0.002:
            return min(stamp, arrival)
        return arrival


@dataclass(frozen=True)
class WallClockConfig:
    """The wall-clock driver's schedule. Times in seconds."""

    #: Spin (poll the bus) this long before each deadline instead of sleeping.
    spin_s: float = 0.0003
    #: The control step follows this frame's arrival by ``phase_offset_s`` (None: the
    #: deadlines free-run from the driver's start).
    phase_frame: str | None = "PLANT_MotorEncoder"
    phase_offset_s: float = 0.002
    #: Phase corrections after the first lock: this fraction of the error per frame, at
    #: most ``phase_slew_s`` (so the lock itself adds no jitter to speak of).
    phase_gain: float = 0.1
    phase_slew_s: float = 0.0001
    #: A phase error above ``phase_relock_s`` in ``phase_relock_frames`` frames in a row,
    #: the errors within ``phase_relock_s`` of each other, is a new phase (the sender
    #: started over, or the lock caught a burst), not jitter: the grid moves to it at
    #: once. Scattered errors (a stalling machine) only slew.
    phase_relock_s: float = 0.001
    phase_relock_frames: int = 3


class WallClockDriver:
    """The firmware on its own control period (see the module docstring)."""

    def __init__(self, firmware: Firmware, bus: BusPort, *,
                 config: WallClockConfig | None = None, clock: Clock | None = None) -> None:
        self.firmware = firmware
        self.bus = bus
        self.config = config or WallClockConfig()
        self.clock = clock or MonotonicClock()
        self.period_s = firmware.config.control_period_s
        self.deadlines = Deadlines(self.period_s, self.clock, spin_s=self.config.spin_s)
        self.rx_time = ReceiveTime()
        name = self.config.phase_frame
        self._phase_id = None if name is None else firmware.codec.info(name).frame_id
        self.locked = False
        self._off_phase: list[float] = []  # the errors in a row above the relock limit
        self.relocks = 0
        self._robot_ids = frozenset(m.frame_id for m in firmware.codec.messages
                                    if "PLANT" in m.senders)
        #: Monotonic time of the last frame received (None: none yet).
        self.last_frame_s: float | None = None
        #: The firmware's fault when the robot's last frame arrived (a fault latched
        #: while the robot was still on the bus, not because it went away).
        self.fault_at_last_frame = Fault.NONE
        #: Monotonic time the first fault was latched (None: none), and the firmware
        #: time of the last host command before it.
        self.fault_latched_s: float | None = None
        self.host_before_fault_s: float | None = None

    @property
    def stats(self) -> PeriodStats:
        return self.deadlines.stats

    def _on_frame(self, msg: can.Message, arrival: float) -> None:
        now = self.rx_time(msg, arrival)
        self.last_frame_s = arrival
        fw = self.firmware
        overruns = self._overruns()
        fw.handle(msg, now)
        if self._overruns() > overruns:
            # the frame showed the firmware's own stall: what else queued meanwhile is
            # history, not live traffic (a burst, stamps too old to trust)
            fw.counters.backlog += discard_backlog(self.bus)
        if msg.arbitration_id in self._robot_ids:
            self.fault_at_last_frame = self.firmware.fault
        if msg.arbitration_id == self._phase_id and not msg.is_error_frame:
            self._lock_phase(now)

    def _lock_phase(self, sample_s: float) -> None:
        dl = self.deadlines
        error = (sample_s + self.config.phase_offset_s - dl.deadline) % self.period_s
        if error > self.period_s / 2.0:
            error -= self.period_s
        cfg = self.config
        off = self._off_phase
        if abs(error) > cfg.phase_relock_s:
            off.append(error)
            del off[:-cfg.phase_relock_frames]
        else:
            off.clear()
        new_phase = len(off) == cfg.phase_relock_frames and \
            max(off) - min(off) <= cfg.phase_relock_s
        if not self.locked or new_phase:
            self.relocks += self.locked
            self.locked = True
            off.clear()
            dl.shift(error)
            return
        slew = cfg.phase_slew_s
        dl.shift(max(-slew, min(slew, error * cfg.phase_gain)))

    def run_once(self, stop: Callable[[], bool] | None = None) -> None:
        """Serve the bus until the next deadline, then run one control step. The step's
        time is its deadline (the task's release time), so the steps are exactly a
        period apart, as the sensor samples they use are; scheduling jitter delays
        the step, it does not stretch the period the speeds are computed over. A
        deadline that has passed always gets its step, even when ``stop()`` holds: a
        loop that wakes from a stall steps first (and finds its own overrun) before
        anything else judges the bus."""
        deadline = self.deadlines.serve(self.bus, self._on_frame, stop)
        if deadline > self.clock.now():
            return  # stopped before the deadline
        self._catch_up()
        host_before = self.firmware.last_host_command_s
        stalls = self.firmware.stalls
        self.firmware.step(deadline)
        if self.firmware.stalls > stalls:
            # woken from a stall: what queued meanwhile is history, not live traffic
            self.firmware.counters.backlog += discard_backlog(self.bus)
        if self.fault_latched_s is None and self.firmware.fault_latched:
            self.fault_latched_s = self.clock.now()
            self.host_before_fault_s = host_before

    def run(self, stop: Callable[[], bool]) -> None:
        """Run periods until ``stop()``, from a fresh deadline grid, the frames that
        queued before the loop discarded (``Firmware.counters.backlog``). Before it
        believes ``stop()`` (the bus gone silent) it reads what is already queued: a
        loop that wakes from a stall has the bus's last frames still to read."""
        self.firmware.counters.backlog += discard_backlog(self.bus)
        self.deadlines.restart()
        while True:
            self.run_once(stop)
            if stop() and not self._read_queued():
                return

    def _overruns(self) -> int:
        record = self.firmware.fault_memory.get(Fault.OVERRUN)
        return 0 if record is None else record.count

    def _catch_up(self) -> None:
        """Handle what queued while the loop was late, before the step judges the
        timeouts (a loop late by less than a stall must not blame the host for frames it
        has not read). A frame handled past the step's bound latches OVERRUN, and the
        rest of the queue is discarded (:meth:`_on_frame`)."""
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self._on_frame(msg, self.clock.now())

    def _read_queued(self) -> bool:
        """Handle the frames already queued; whether there were any."""
        got = False
        while (msg := self.bus.recv(timeout=0.0)) is not None:
            self._on_frame(msg, self.clock.now())
            got = True
        return got

    def summary(self) -> FirmwareLoopFigures:
        loop = self.stats.summary()
        return FirmwareLoopFigures(**vars(loop), phase_locked=self.locked,
                                   phase_relocks=self.relocks)


# -- real-time scheduling ---------------------------------------------------------------
_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass(frozen=True)
class Scheduling:
    """What the OS granted: SCHED_FIFO for the calling thread, locked memory."""

    fifo: bool
    memory_locked: bool
    detail: str

    @property
    def realtime(self) -> bool:
        return self.fifo


def realtime_allowed() -> bool:
    """Whether SCHED_FIFO is granted here (probed on a throwaway thread, so the caller's
    own scheduling is left alone)."""
    import threading

    out: list[bool] = []
    probe = threading.Thread(target=lambda: out.append(realtime_scheduling().realtime))
    probe.start()
    probe.join()
    return out == [True]


def realtime_scheduling(priority: int = 10) -> Scheduling:
    """Ask for SCHED_FIFO at ``priority`` (the calling thread) and mlockall; a user
    without the privilege keeps normal scheduling and is told so in ``detail``."""
    notes = []
    fifo = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        fifo = True
    except (AttributeError, OSError) as err:
        notes.append(f"SCHED_FIFO refused ({err})")
    locked = False
    libc_name = ctypes.util.find_library("c")
    if libc_name is not None:
        libc = ctypes.CDLL(libc_name, use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
            locked = True
        else:
            notes.append(f"mlockall refused ({os.strerror(ctypes.get_errno())})")
    else:
        notes.append("no C library for mlockall")
    detail = "; ".join(notes) if notes else f"SCHED_FIFO priority {priority}, memory locked"
    return Scheduling(fifo, locked, detail)
