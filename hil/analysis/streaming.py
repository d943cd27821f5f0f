"""Running figures of a run's per-cycle samples: what the report needs from the whole
traverse without keeping the traverse in memory (memory flat in the network's length).

- :class:`Startup`: the start-up rule (the first cycle from which the mean track speed
  over STARTUP_WINDOW_CYCLES reaches STARTUP_FRACTION of the command) one sample at a time;
- :class:`StartGate`: holds the samples before start-up back and drops them once it has
  ended; when it never ends the rule counts every sample, and the gate hands them over
  at the end;
- :class:`SectionWatch`: per pipe section, the first and last sample inside it and in
  its steady part, and between them the largest slips and motor current and the mean
  spring compression. Those are kept per block of :data:`BLOCK` samples, so a window
  over many blocks costs one merge per block, whatever the network's length.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Generic, NamedTuple, TypeVar

from sim_plant.network import Network

Triple = tuple[float, float, float]

#: Samples per block of :class:`SectionWatch`.
BLOCK = 256


class Startup:
    """The start-up rule one sample at a time: start-up ends at the first sample whose
    mean track speed over the ``window`` samples before it reaches ``fraction`` of the
    target."""

    def __init__(self, mm_per_count: float, target_mm_s: float, window: int,
                 fraction: float) -> None:
        self.mm_per_count = mm_per_count
        self.limit = fraction * abs(target_mm_s)
        self._recent: deque[tuple[float, float]] = deque(maxlen=window + 1)
        #: Index of the sample at which start-up ended (None: not yet).
        self.index: int | None = None
        self.samples = 0

    def add(self, time_s: float, counts: tuple[int, int, int]) -> bool:
        """Take the next sample; whether start-up has ended at or before it."""
        i = self.samples
        self.samples += 1
        if self.index is not None:
            return True
        recent = self._recent
        mean = (float(counts[0]) + float(counts[1]) + float(counts[2])) / 3.0
        recent.append((time_s, mean))
        if len(recent) == recent.maxlen:
            t0, m0 = recent[0]
            moved = (mean - m0) * self.mm_per_count
            span = time_s - t0
            speed = moved / span if span else (math.inf if moved else math.nan)
            if abs(speed) >= self.limit:
                self.index = i
                return True
        return False


S = TypeVar("S")


class StartGate(Generic[S]):
    """The start-up rule with the samples before its end held back: :meth:`add` says
    whether a sample counts (start-up has ended at or before it); the held samples are
    dropped once it ends and stay in :attr:`held` when it never does (the rule then
    counts every sample)."""

    def __init__(self, startup: Startup) -> None:
        self.startup = startup
        self.held: list[S] = []

    def add(self, time_s: float, counts: tuple[int, int, int], sample: S) -> bool:
        if self.startup.add(time_s, counts):
            self.held.clear()
            return True
        self.held.append(sample)
        return False


class CycleSample(NamedTuple):
    """One cycle of the report's series (the truth, the sprocket encoder totals, the
    springs, the motor current)."""

    time_s: float
    position_mm: float
    counts: tuple[int, int, int]
    slip: Triple
    compression_mm: Triple
    current_a: float


class _Window(NamedTuple):
    """Figures over consecutive samples: the largest |slip| per track (NaN once a slip
    was NaN), the sum and number of the spring compressions without a NaN, the largest
    |motor current| (NaN ignored)."""

    slip: Triple
    compression_sum: Triple
    compression_n: int
    current: float


EMPTY = _Window((-math.inf, -math.inf, -math.inf), (0.0, 0.0, 0.0), 0, 0.0)


def nan_max(a: float, b: float) -> float:
    """The larger of two, NaN if either is (numpy's max)."""
    if a != a or b != b:
        return math.nan
    return a if a >= b else b


def _add(w: _Window, s: CycleSample) -> _Window:
    sa, sb, sc = s.slip
    ws = w.slip
    slip = (nan_max(ws[0], abs(sa)), nan_max(ws[1], abs(sb)), nan_max(ws[2], abs(sc)))
    comp, n = w.compression_sum, w.compression_n
    ca, cb, cc = s.compression_mm
    if ca == ca and cb == cb and cc == cc:
        comp, n = (comp[0] + ca, comp[1] + cb, comp[2] + cc), n + 1
    current = s.current_a
    top = w.current if current != current or abs(current) <= w.current else abs(current)
    return _Window(slip, comp, n, top)


def _merge(a: _Window, b: _Window) -> _Window:
    ca, cb = a.compression_sum, b.compression_sum
    return _Window(
        (nan_max(a.slip[0], b.slip[0]), nan_max(a.slip[1], b.slip[1]),
         nan_max(a.slip[2], b.slip[2])),
        (ca[0] + cb[0], ca[1] + cb[1], ca[2] + cb[2]), a.compression_n + b.compression_n,
        max(a.current, b.current))


@dataclass
class Span:
    """The samples of one pipe section that meet a condition: the first and the last,
    how many, and the figures between the first and the last (see :class:`SectionWatch`)."""

    first: CycleSample | None = None
    first_i: int = 0
    last: CycleSample | None = None
    last_i: int = 0
    count: int = 0
    #: From the first sample to the end of its block (complete once that block closed).
    head: _Window = EMPTY
    #: To the last sample: from the first (same block) or from its block's start.
    to_last: _Window = EMPTY


@dataclass(frozen=True)
class WindowFigures:
    """The figures of a :class:`Span` from its first to its last sample."""

    max_abs_slip: Triple
    mean_compression_mm: Triple
    max_abs_current_a: float


class SectionWatch:
    """Per pipe section of ``network``: the samples inside it and those (after start-up)
    in its steady part, where the whole robot (``half_length_mm`` either side of its
    centre) lies in the section."""

    def __init__(self, network: Network, half_length_mm: float) -> None:
        segments = network.segments
        self._starts = [seg.s_start_mm for seg in segments]
        self._ends = [seg.s_end_mm for seg in segments]
        self._steady = [(seg.s_start_mm + half_length_mm, seg.s_end_mm - half_length_mm)
                        for seg in segments]
        self.inside = [Span() for _ in segments]
        self.steady = [Span() for _ in segments]
        self.samples = 0
        self._blocks: list[_Window] = []  # the closed blocks
        self._acc = EMPTY  # the open block, from its start to the last sample
        self._heads: list[Span] = []  # spans whose first sample is in the open block

    def add(self, s: CycleSample, started: bool) -> None:
        i = self.samples
        self.samples += 1
        if i and i % BLOCK == 0:
            self._blocks.append(self._acc)
            self._acc = EMPTY
            self._heads.clear()
        self._acc = _add(self._acc, s)
        for span in self._heads:
            span.head = _add(span.head, s)
        pos = s.position_mm
        k = bisect.bisect_right(self._starts, pos) - 1 if pos == pos else -1
        if k < 0 or pos >= self._ends[k]:
            return
        self._note(self.inside[k], i, s)
        lo, hi = self._steady[k]
        if started and hi > lo and lo <= pos <= hi:
            self._note(self.steady[k], i, s)

    def _note(self, span: Span, i: int, s: CycleSample) -> None:
        if span.first is None:
            span.first, span.first_i, span.head = s, i, _add(EMPTY, s)
            self._heads.append(span)
        span.last, span.last_i = s, i
        span.count += 1
        span.to_last = span.head if i // BLOCK == span.first_i // BLOCK else self._acc

    def window(self, span: Span) -> WindowFigures:
        """The figures from the span's first sample to its last."""
        b0, b1 = span.first_i // BLOCK, span.last_i // BLOCK
        w = span.to_last
        if b1 != b0:
            w = span.head
            for block in self._blocks[b0 + 1:b1]:
                w = _merge(w, block)
            w = _merge(w, span.to_last)
        n = w.compression_n
        comp = (w.compression_sum[0] / n, w.compression_sum[1] / n,
                w.compression_sum[2] / n) if n else (math.nan, math.nan, math.nan)
        return WindowFigures(w.slip, comp, w.current)

    def sections(self) -> Iterator[tuple[int, Span, Span]]:
        """Per section reached: its index, its inside span and its steady span."""
        for k, inside in enumerate(self.inside):
            if inside.first is not None:
                yield k, inside, self.steady[k]
