"""Receiver side of the E2E Profile 1 alive counter, made time-aware.

A 4-bit counter (0..14) cannot tell a frame 13 periods old from one 2 periods ahead.
The receiver therefore judges a counter against the time since the last accepted frame
of the same message and that message's cycle time (DBC ``GenMsgCycleTime``):

- ``ahead`` = (counter - last) mod 15 must be at least 1 and at most the number of
  cycles that can have passed, ``round(elapsed / cycle) + 1``: a frame cannot claim that
  frames were lost when no time went by for them to be sent in;
- the same counter again with the same payload is a duplicate (rejected, harmless); with
  a different payload it is a stale frame (a replay 15 frames old, or a forgery);
- a frame one to three behind is a late or reordered frame (rejected, harmless);
- anything else ahead of the allowed window is a stale frame;
- after a gap of 14 cycles or more the counter is ambiguous: the receiver resynchronises
  only on ``resync_frames`` consecutive frames (counter +1 each, each at least half a
  cycle after the one before), never on a single frame.

:meth:`FreshnessCheck.check` judges without changing anything; the caller checks the
frame's content too (physics) and only then calls :meth:`FreshnessCheck.commit`, so a
frame rejected for its content does not move the reference either.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

from dbc.codec import COUNTER_MODULO

#: Frames behind the reference by at most this are late or reordered, not stale.
LATE_FRAMES = 3


class Verdict(enum.Enum):
    FRESH = "fresh"  # use it (after the content checks), then commit
    DUPLICATE = "duplicate"  # same counter, same payload
    LATE = "late"  # 1..LATE_FRAMES behind: delayed or reordered
    STALE = "stale"  # cannot be explained by loss, delay or reordering: replay/forgery
    RESYNC = "resync"  # after a long gap, collecting consecutive frames

    @property
    def evidence(self) -> bool:
        """A verdict a healthy bus cannot produce (loss, delay, duplication and
        reordering never do)."""
        return self is Verdict.STALE


@dataclass
class _Track:
    counter: int
    time_s: float
    payload: bytes
    run: list[tuple[int, float]] = field(default_factory=list)


@dataclass
class FreshnessCheck:
    """Per-message freshness of protected frames; times in seconds of the receiver's
    clock (the firmware's time argument, or the plant's cycle time)."""

    resync_frames: int = 3
    _tracks: dict[str, _Track] = field(default_factory=dict)
    counts: dict[Verdict, int] = field(default_factory=dict)
    #: Cycles the last FRESH frame covers: its counter step from the reference, or
    #: (after a resynchronisation) the cycles elapsed.
    span_cycles: int = 1

    def check(self, name: str, counter: int, payload: bytes, now_s: float,
              cycle_s: float) -> Verdict:
        verdict = self._judge(name, counter, payload, now_s, cycle_s)
        if verdict is not Verdict.FRESH:
            self.counts[verdict] = self.counts.get(verdict, 0) + 1
        return verdict

    def _judge(self, name: str, counter: int, payload: bytes, now_s: float,
               cycle_s: float) -> Verdict:
        track = self._tracks.get(name)
        self.span_cycles = 1
        if track is None:
            return Verdict.FRESH
        elapsed = max(0.0, now_s - track.time_s) / cycle_s
        if elapsed >= COUNTER_MODULO - 1 - 0.5:
            self.span_cycles = int(elapsed + 0.5)
            return self._resync(track, counter, now_s, cycle_s)
        ahead = (counter - track.counter) % COUNTER_MODULO
        self.span_cycles = ahead
        if ahead == 0:
            return Verdict.DUPLICATE if payload == track.payload else Verdict.STALE
        if ahead <= int(elapsed + 0.5) + 1:
            return Verdict.FRESH
        if COUNTER_MODULO - ahead <= LATE_FRAMES:
            return Verdict.LATE
        return Verdict.STALE

    def _resync(self, track: _Track, counter: int, now_s: float, cycle_s: float) -> Verdict:
        run = track.run
        if run and ((counter - run[-1][0]) % COUNTER_MODULO != 1 or
                    now_s - run[-1][1] < 0.5 * cycle_s):
            run.clear()
        if len(run) + 1 >= self.resync_frames:
            run.clear()
            return Verdict.FRESH
        run.append((counter, now_s))
        return Verdict.RESYNC

    def commit(self, name: str, counter: int, payload: bytes, now_s: float) -> None:
        """Make an accepted frame the reference of its message."""
        self._tracks[name] = _Track(counter, now_s, payload)

    @property
    def rejected(self) -> int:
        return sum(self.counts.values())
