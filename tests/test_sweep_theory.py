"""The climb's traction limits and slip (hil/sweep/theory.py) against the plant's terms."""

from __future__ import annotations

import pytest

from hil.sweep.theory import (
    climb_normal_force_n,
    climb_preload_limit_mm,
    climb_preload_slide_mm,
    climb_slip,
)
from sim_plant import PAPER_ROBOT
from sim_plant.drivetrain import traction
from sim_plant.params import GRAVITY_M_S2


def test_normal_force_is_the_preload_spring_force() -> None:
    p = PAPER_ROBOT
    assert climb_normal_force_n(p) == pytest.approx(p.module_stiffness_n_per_mm *
                                                    p.spring_preload_mm)


def test_climb_slip_balances_weight_and_rolling_resistance() -> None:
    p = PAPER_ROBOT
    s = climb_slip(p)
    assert s is not None and s == pytest.approx(0.0055, abs=0.0001)
    n = climb_normal_force_n(p)
    grip = 3 * p.wall_friction * n * traction(s, p.traction_slip_scale)[0]
    assert grip == pytest.approx(p.mass_kg * GRAVITY_M_S2 + 3 * p.rolling_resistance * n)


def test_limits_order_and_the_climb_limit_is_where_slip_runs_away() -> None:
    p = PAPER_ROBOT
    slide, climb = climb_preload_slide_mm(p, 0.5), climb_preload_limit_mm(p, 0.5)
    assert slide < climb == pytest.approx(0.6548, abs=1e-4)
    above = p.with_overrides({"spring_preload_mm": repr(climb * 1.02)})
    below = p.with_overrides({"spring_preload_mm": repr(climb * 0.98)})
    assert climb_slip(above) is not None and climb_slip(below) is None
    assert climb_preload_limit_mm(p, p.rolling_resistance) == float("inf")
