"""The slip figures' definitions: crossings, latency, false alarms."""

from __future__ import annotations

import math

from hil.analysis.estimation import EstimateRow, _SlipFigures

NAN = math.nan


def _row(t: float, true_a: float, est_a: float | None) -> EstimateRow:
    """Track A's truth and estimate (None: not valid); B and C quiet and valid."""
    est = 0.0 if est_a is None else est_a
    return EstimateRow(t, 0.0, 0, (true_a, 0.0, 0.0), (0, 0, 0), (est, 0.0, 0.0),
                       (0.01, 0.01, 0.01), (est_a is not None, True, True), False, NAN, NAN,
                       NAN, -1, False, False)


def _figures(rows: list[EstimateRow]) -> _SlipFigures:
    fig = _SlipFigures()
    for row in rows:
        fig.add(row)
    return fig


def test_a_late_estimate_of_a_real_slip_is_a_late_detection_not_a_false_alarm() -> None:
    # track A truly slips 0.2 from t = 1 s; its estimate is valid only from t = 3.9 s
    rows = [_row(k * 0.02, 0.2 if k >= 50 else 0.0,
                 (0.19 if k >= 50 else 0.0) if k >= 195 else None) for k in range(300)]
    fig = _figures(rows)
    assert fig.false_alarms == 0
    assert fig.latency(0) == 2.9


def test_an_estimate_crossing_with_no_slip_is_a_false_alarm() -> None:
    # no true slip at all; the estimate jumps to 0.08 at t = 2 s
    rows = [_row(k * 0.02, 0.0, 0.08 if 100 <= k < 110 else 0.0) for k in range(300)]
    fig = _figures(rows)
    assert fig.false_alarms == 1
    assert fig.latency(0) is None
    # the same jump more than 1 s after a real slip ended is a false alarm too
    rows = [_row(k * 0.02, 0.2 if k < 20 else 0.0,
                 0.2 if k < 20 else 0.08 if 150 <= k < 160 else 0.0) for k in range(300)]
    assert _figures(rows).false_alarms == 1
