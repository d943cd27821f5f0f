"""The report's running figures against the same figures computed over the whole
series at once (numpy): a robot that runs forward, stops, slides back through sections
and forward again, over many blocks of samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.analysis.series import STARTUP_FRACTION, STARTUP_WINDOW_CYCLES
from hil.analysis.streaming import BLOCK, CycleSample, SectionWatch, Startup
from sim_plant import load_network
from tests.helpers import SHORT

NETWORK = load_network(SHORT)
HALF = 100.0
MM_PER_COUNT = 0.5
TARGET = 50.0


def _samples(rng: np.random.Generator, n: int) -> list[CycleSample]:
    """A standstill, a ramp, driving at the target, a slide back and forward again."""
    speed = np.concatenate([np.zeros(40), np.linspace(0, TARGET, 30),
                            np.full(n - 70, TARGET)])
    speed[n // 2:n // 2 + 300] = -30.0  # slides back through a section boundary
    t = np.arange(n) * 0.02
    pos = np.cumsum(speed * 0.02)
    counts = np.floor(pos[:, None] / MM_PER_COUNT + rng.normal(0, 0.3, (n, 3))).astype(int)
    slip = rng.normal(0, 0.01, (n, 3))
    comp = rng.normal(2.0, 0.3, (n, 3))
    comp[rng.random(n) < 0.05, 1] = math.nan  # springs frames not yet seen / lost
    current = rng.normal(0.5, 0.2, n)
    current[rng.random(n) < 0.02] = math.nan
    def three(row: np.ndarray) -> tuple[float, float, float]:
        return float(row[0]), float(row[1]), float(row[2])

    return [CycleSample(float(t[i]), float(pos[i]),
                        (int(counts[i, 0]), int(counts[i, 1]), int(counts[i, 2])),
                        three(slip[i]), three(comp[i]), float(current[i])) for i in range(n)]


def _startup_reference(counts: np.ndarray, t: np.ndarray) -> int:
    n = STARTUP_WINDOW_CYCLES
    mean = counts.mean(axis=1)
    speed = (mean[n:] - mean[:-n]) * MM_PER_COUNT / (t[n:] - t[:-n])
    reached = np.nonzero(np.abs(speed) >= STARTUP_FRACTION * TARGET)[0]
    return int(reached[0]) + n if reached.size else 0


@pytest.mark.parametrize("seed", [1, 2])
def test_running_figures_equal_the_whole_series(seed: int) -> None:
    samples = _samples(np.random.default_rng(seed), 12 * BLOCK + 17)
    t = np.array([s.time_s for s in samples])
    pos = np.array([s.position_mm for s in samples])
    counts = np.array([s.counts for s in samples], dtype=float)
    slip = np.array([s.slip for s in samples])
    comp = np.array([s.compression_mm for s in samples])
    current = np.array([s.current_a for s in samples])
    startup = Startup(MM_PER_COUNT, TARGET, STARTUP_WINDOW_CYCLES, STARTUP_FRACTION)
    watch = SectionWatch(NETWORK, HALF)
    for s in samples:
        watch.add(s, startup.add(s.time_s, s.counts))
    start = _startup_reference(counts, t)
    assert start > 0 and startup.index == start
    started = np.arange(len(t)) >= start
    checked = 0
    for k, inside, steady in watch.sections():
        seg = NETWORK.segments[k]
        idx = np.nonzero((pos >= seg.s_start_mm) & (pos < seg.s_end_mm))[0]
        assert (inside.first_i, inside.last_i, inside.count) == (idx[0], idx[-1], idx.size)
        lo, hi = seg.s_start_mm + HALF, seg.s_end_mm - HALF
        sidx = np.nonzero((pos >= lo) & (pos <= hi) & started)[0]
        assert steady.count == sidx.size
        for span, index in ((inside, idx), (steady, sidx)):
            if index.size == 0:
                continue
            i0, i1 = int(index[0]), int(index[-1])
            assert (span.first_i, span.last_i) == (i0, i1)
            got = watch.window(span)
            window = comp[i0:i1 + 1]
            window = window[~np.isnan(window).any(axis=1)]
            assert got.max_abs_slip == tuple(np.max(np.abs(slip[i0:i1 + 1]), axis=0))
            assert got.mean_compression_mm == pytest.approx(tuple(window.mean(axis=0)),
                                                            rel=1e-12)
            assert got.max_abs_current_a == np.nanmax(np.abs(current[i0:i1 + 1]),
                                                      initial=0.0)
            checked += (i1 // BLOCK) > (i0 // BLOCK)  # windows over several blocks
    assert checked >= 2


def test_startup_that_never_ends_counts_no_sample_as_started() -> None:
    startup = Startup(MM_PER_COUNT, TARGET, STARTUP_WINDOW_CYCLES, STARTUP_FRACTION)
    for i in range(100):  # half the target speed: never reached
        assert not startup.add(i * 0.02, (i, i, i))
    assert startup.index is None
