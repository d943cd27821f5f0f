"""Bus-level safety checks of the firmware: babbling node, error frames / bus-off.

Kept apart from the control code; :class:`~firmware_model.firmware.Firmware` calls into a
:class:`SafetyMonitor` from its receive path and its control step. Nothing here sends a
frame or reads a clock: times are given by the caller.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import can

#: SocketCAN error-frame class bit for bus-off (linux/can/error.h, CAN_ERR_BUSOFF); python-can
#: passes the error class in the arbitration ID of an error frame.
CAN_ERR_BUSOFF = 0x40


@dataclass(frozen=True)
class SafetyConfig:
    """Thresholds of the bus-level checks. Times in seconds."""

    #: Babbling node: more than ``babble_rate_factor`` times the expected frame rate
    #: (from the DBC's cycle times) over the last ``babble_window_periods`` control
    #: periods. A sliding window, so floods that come and go add up.
    babble_window_periods: int = 10
    babble_rate_factor: float = 2.5
    #: This many error frames within ``error_window_s`` is a bus error.
    error_frames_limit: int = 5
    error_window_s: float = 1.0

    def __post_init__(self) -> None:
        if self.babble_window_periods < 1 or not self.babble_rate_factor > 1.0:
            raise ValueError("babble window must be >= 1 period and the factor > 1")
        if self.error_frames_limit < 1 or self.error_window_s <= 0.0:
            raise ValueError("error-frame thresholds must be positive")


@dataclass
class SafetyMonitor:
    """State of the bus-level checks; ``None`` from a check means "no fault"."""

    config: SafetyConfig = field(default_factory=SafetyConfig)
    #: Frames per control period a healthy bus brings (set from the DBC by the firmware).
    expected_frames_per_period: float = 10.0
    frames_this_period: int = 0
    _window: deque[int] = field(default_factory=deque)
    error_frames: int = 0
    _error_times: deque[float] = field(default_factory=deque)

    def on_frame(self) -> None:
        self.frames_this_period += 1

    @property
    def babble_limit(self) -> float:
        """Frames over the window beyond which the bus is flooded."""
        cfg = self.config
        return cfg.babble_rate_factor * self.expected_frames_per_period * \
            cfg.babble_window_periods

    def end_period(self) -> bool:
        """Close one control period; True when a babbling node is detected."""
        window = self._window
        window.append(self.frames_this_period)
        if len(window) > self.config.babble_window_periods:
            window.popleft()
        self.frames_this_period = 0
        return sum(window) > self.babble_limit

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


@dataclass(frozen=True)
class SenderConfig:
    """Thresholds of the second-sender check (docs/stalls.md)."""

    #: More frames of one message over its last ``window_cycles`` cycle times than
    #: ``rate_factor`` x the expected count + ``slack_frames``: two senders of it.
    window_cycles: int = 25
    rate_factor: float = 1.6
    slack_frames: int = 3
    #: At least ``conflict_limit`` of a message's last ``conflict_frames`` intact frames
    #: behind the accepted counter sequence (late): two interleaved sequences.
    conflict_frames: int = 10
    conflict_limit: int = 5

    def __post_init__(self) -> None:
        if self.window_cycles < 1 or not self.rate_factor > 1.0 or self.slack_frames < 0:
            raise ValueError("second-sender rate thresholds: window >= 1, factor > 1")
        if not 1 <= self.conflict_limit <= self.conflict_frames:
            raise ValueError("second-sender conflict limit must be in 1..conflict_frames")


@dataclass
class _Stream:
    times: deque[float] = field(default_factory=deque)
    behind: deque[bool] = field(default_factory=deque)


@dataclass
class SenderCheck:
    """Two senders of one message: its frames (those intact by E2E) come faster than
    its cycle time allows, or their alive counters interleave (many behind the accepted
    sequence). A single sender that delays, duplicates or reorders a few frames does
    neither; a second host, started by mistake or by someone else, does both."""

    config: SenderConfig = field(default_factory=SenderConfig)
    _streams: dict[str, _Stream] = field(default_factory=dict)

    def on_frame(self, name: str, now: float, cycle_s: float, behind: bool) -> str | None:
        """One intact frame of ``name`` received at ``now``; ``behind``: its counter
        was behind the accepted sequence. Why it shows a second sender (None: it does
        not)."""
        cfg = self.config
        stream = self._streams.setdefault(name, _Stream())
        times, flags = stream.times, stream.behind
        times.append(now)
        window = cfg.window_cycles * cycle_s
        while now - times[0] > window:
            times.popleft()
        flags.append(behind)
        if len(flags) > cfg.conflict_frames:
            flags.popleft()
        limit = cfg.rate_factor * cfg.window_cycles + cfg.slack_frames
        if len(times) > limit:
            return (f"{name}: {len(times)} frames within {window:.2f} s "
                    f"(cycle {cycle_s * 1000.0:g} ms: at most {limit:.0f})")
        late = sum(flags)
        if late >= cfg.conflict_limit:
            return (f"{name}: {late} of its last {len(flags)} frames behind the accepted "
                    "alive-counter sequence (two interleaved senders)")
        return None
