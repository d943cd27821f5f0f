"""The time-aware alive-counter check (dbc/counter.py): fresh, duplicate, late, stale,
and resynchronisation after a long gap on several frames, never on one."""

from __future__ import annotations

import pytest

from dbc.codec import COUNTER_MODULO
from dbc.counter import FreshnessCheck, Verdict

CYCLE = 0.02


def feed(check: FreshnessCheck, n: int, start: int = 0, t0: float = 0.0) -> tuple[int, float]:
    """``n`` in-time frames (counter + 1, one cycle apart); the last counter and time."""
    counter, now = start, t0
    for k in range(n):
        counter, now = (start + k) % COUNTER_MODULO, t0 + k * CYCLE
        assert check.check("M", counter, bytes([counter]), now, CYCLE) is Verdict.FRESH
        check.commit("M", counter, bytes([counter]), now)
    return counter, now


def test_in_time_frames_are_fresh():
    check = FreshnessCheck()
    feed(check, 40)
    assert check.rejected == 0


@pytest.mark.parametrize(("age", "verdict"), [(13, Verdict.STALE), (14, Verdict.FRESH),
                                              (15, Verdict.STALE), (4, Verdict.STALE),
                                              (1, Verdict.LATE), (3, Verdict.LATE)])
def test_replay_right_after_a_frame(age, verdict):
    """An old frame arriving with no time gone by: ages 13 and 15 are caught by the
    counter alone, age 14 (+1) only by its content (the firmware's physics check)."""
    check = FreshnessCheck()
    last, now = feed(check, 30)
    old = (last - age) % COUNTER_MODULO
    assert check.check("M", old, b"old", now, CYCLE) is verdict


def test_duplicate_is_harmless_but_changed_payload_is_stale():
    check = FreshnessCheck()
    last, now = feed(check, 5)
    assert check.check("M", last, bytes([last]), now, CYCLE) is Verdict.DUPLICATE
    assert check.check("M", last, b"other", now, CYCLE) is Verdict.STALE
    assert Verdict.STALE.evidence and not Verdict.DUPLICATE.evidence


@pytest.mark.parametrize("lost", [1, 3, 5, 9, 12])
def test_a_genuine_gap_costs_no_extra_frame(lost):
    """n frames lost: the next one is ahead by n + 1 after n + 1 cycles, and taken."""
    check = FreshnessCheck()
    last, now = feed(check, 10)
    counter = (last + lost + 1) % COUNTER_MODULO
    assert check.check("M", counter, b"x", now + (lost + 1) * CYCLE, CYCLE) is Verdict.FRESH
    assert check.span_cycles == lost + 1


def test_after_a_long_gap_one_frame_never_resynchronises():
    check = FreshnessCheck()
    last, now = feed(check, 10)
    later = now + 40 * CYCLE
    verdicts = [check.check("M", (last + 1 + k) % COUNTER_MODULO, b"x", later + k * CYCLE,
                            CYCLE) for k in range(3)]
    assert verdicts == [Verdict.RESYNC, Verdict.RESYNC, Verdict.FRESH]


def test_old_frames_in_a_burst_cannot_resynchronise():
    """Consecutive old frames replayed back to back (no time between them) never make
    the run that a resynchronisation needs."""
    check = FreshnessCheck()
    last, now = feed(check, 10)
    later = now + 40 * CYCLE
    for k in range(10):
        assert check.check("M", (last + 1 + k) % COUNTER_MODULO, b"x", later,
                           CYCLE) is Verdict.RESYNC
