"""Bus-level safety checks of the firmware: babbling node, error frames / bus-off,
SIM_Sync plausibility and SYNC loss.

Kept apart from the control code; :class:`~firmware_model.firmware.Firmware` calls into a
:class:`SafetyMonitor` from its receive path and its control step. Nothing here sends a
frame or reads a clock: times are given by the caller.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import can

#: SocketCAN error-frame class bit for bus-off (linux/can/error.h, CAN_ERR_BUSOFF); python-can
#: passes the error class in the arbitration ID of an error frame.
CAN_ERR_BUSOFF = 0x40


@dataclass(frozen=True)
class SafetyConfig:
    """Thresholds of the bus-level checks. Times in seconds."""

    #: More frames than this received within one control period is a flood ...
    babble_frames_per_period: int = 40
    #: ... and this many flooded periods in a row is a babbling node.
    babble_periods: int = 2
    #: This many error frames within ``error_window_s`` is a bus error.
    error_frames_limit: int = 5
    error_window_s: float = 1.0
    #: A SIM_Sync missing this long (monotonic time, see ``Firmware.check_timeouts``) in
    #: lockstep means the plant is gone.
    sync_timeout_s: float = 0.25
    #: SimTime must equal Cycle x period to within this (the SimTime resolution is 1e-5 s).
    sync_time_tolerance_s: float = 4e-6

    def __post_init__(self) -> None:
        if self.babble_frames_per_period < 1 or self.babble_periods < 1:
            raise ValueError("babble thresholds must be >= 1")
        if self.error_frames_limit < 1 or self.error_window_s <= 0.0:
            raise ValueError("error-frame thresholds must be positive")
        if not self.sync_timeout_s > 0.0:
            raise ValueError("sync timeout must be positive")


@dataclass
class SafetyMonitor:
    """State of the bus-level checks; ``None`` from a check means "no fault"."""

    config: SafetyConfig = field(default_factory=SafetyConfig)
    frames_this_period: int = 0
    flooded_periods: int = 0
    error_frames: int = 0
    rejected_sync: int = 0
    last_sync_cycle: int | None = None
    last_sync_wall: float | None = None
    _error_times: deque[float] = field(default_factory=deque)

    def on_frame(self) -> None:
        self.frames_this_period += 1

    def end_period(self) -> bool:
        """Close one control period; True when a babbling node is detected."""
        flooded = self.frames_this_period > self.config.babble_frames_per_period
        self.flooded_periods = self.flooded_periods + 1 if flooded else 0
        self.frames_this_period = 0
        return self.flooded_periods >= self.config.babble_periods

    def on_error_frame(self, msg: can.Message, now: float) -> bool:
        """An error frame reported by the interface; True when it means a bus error
        (bus-off at once, otherwise too many error frames within the window)."""
        self.error_frames += 1
        if msg.arbitration_id & CAN_ERR_BUSOFF:
            return True
        self._error_times.append(now)
        while self._error_times and now - self._error_times[0] > self.config.error_window_s:
            self._error_times.popleft()
        return len(self._error_times) >= self.config.error_frames_limit

    def sync_ok(self, sim_time: float, cycle: int, period_s: float) -> bool:
        """Plausibility of an (unprotected) SIM_Sync: SimTime = Cycle x period, and the
        cycle moves forward (a single flipped bit breaks one or the other). A rejected
        SYNC is counted."""
        ok = math.isfinite(sim_time) and abs(sim_time - cycle * period_s) <= \
            self.config.sync_time_tolerance_s
        last = self.last_sync_cycle
        if ok and last is not None:
            ok = cycle > last
        if ok:
            self.last_sync_cycle = cycle
        else:
            self.rejected_sync += 1
        return ok

    def sync_seen(self, wall_now: float | None) -> None:
        if wall_now is not None:
            self.last_sync_wall = wall_now

    def sync_lost(self, wall_now: float) -> bool:
        last = self.last_sync_wall
        return last is not None and wall_now - last > self.config.sync_timeout_s
