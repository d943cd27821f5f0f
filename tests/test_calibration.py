"""Standstill calibration: the firmware's hold after an ARM, the estimator's zero-velocity
update (ZUPT) that learns the gyro bias during it, and the shared encoder unwrapping."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_model import State
from firmware_model.encoder import Encoder
from firmware_model.estimator import Measurements, SlipEstimator
from hil.wiring import estimator_config_for
from sim_plant import PAPER_ROBOT
from sim_plant.network import load_network
from tests.fakes import Driver

#: The paper robot's calibration, as a run configures the firmware.
CONFIG = estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output")
DT = 0.02
_S, _C = slice(4, 7), slice(2, 4)
_B = slice(7, 9)


def test_zupt_learns_the_gyro_bias_and_holds_slip_and_curvature():
    rng = np.random.default_rng(5)
    bias = (0.0012, -0.0008)
    est = SlipEstimator(CONFIG)
    p_slip = est.ekf.P[_S, _S].copy()
    p_curv = est.ekf.P[_C, _C].copy()
    for _ in range(50):  # the 1 s hold
        est.step(DT, Measurements(
            track_speed_mm_s=(0.0, 0.0, 0.0), shaft_speed_mm_s=0.0,
            gyro_yz_rad_s=(bias[0] + float(rng.normal(0.0, 0.002)),
                           bias[1] + float(rng.normal(0.0, 0.002))),
            odometer_speed_mm_s=0.0, standstill=True))
    b_est = est.ekf.x[_B, 0]
    b_std = np.sqrt(np.diag(est.ekf.P[_B, _B]))
    assert float(b_std.max()) < 0.0003  # from 0.001: about 0.002 / sqrt(50)
    assert np.all(np.abs(b_est - bias) < 3.0 * b_std)
    assert abs(float(est.ekf.x[1, 0])) < 0.01  # speed pinned to zero
    np.testing.assert_allclose(est.ekf.P[_S, _S], p_slip, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(est.ekf.P[_C, _C], p_curv, rtol=1e-9, atol=1e-15)


def test_moving_without_zupt_learns_the_bias_less():
    rng = np.random.default_rng(5)
    est = SlipEstimator(CONFIG)
    for _ in range(50):
        est.step(DT, Measurements(track_speed_mm_s=(50.0, 50.0, 50.0),
                                  shaft_speed_mm_s=50.0,
                                  gyro_yz_rad_s=(float(rng.normal(0.0, 0.002)),
                                                 float(rng.normal(0.0, 0.002))),
                                  odometer_speed_mm_s=50.0))
    moving = float(np.sqrt(est.ekf.P[7, 7]))
    assert moving > 0.0003


def _driver(codec, hold_s: float | None = None):
    estimator = estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output")
    extra = {} if hold_s is None else {"calibration_hold_s": hold_s}
    return Driver(codec, estimator=estimator, **extra)


def _arm_and_run(drv, cycles: int) -> list[tuple[State, int]]:
    out = []
    drv.cycle_frames()
    for k in range(cycles):
        drv.host("ARM" if k == 0 else "NONE", 50.0)
        frames = drv.cycle_frames()
        modes = [c["Mode"] for c in drv.decoded(frames, "FW_MotorCommand")]
        out.append((drv.fw.state, int(modes[-1])))
    return out


def test_firmware_holds_armed_and_braked_for_the_calibration_time(codec):
    drv = _driver(codec)
    hold_s = drv.fw.config.calibration_hold_s
    assert hold_s == pytest.approx(3.0)
    hold_cycles = round(hold_s / drv.period)
    seen = _arm_and_run(drv, hold_cycles + 10)
    assert all(s is State.ARMED and mode == 0 for s, mode in seen[:hold_cycles])
    assert seen[hold_cycles] == (State.RUNNING, 1)


def test_no_hold_without_estimator_or_with_zero_hold(codec):
    for drv in (Driver(codec), _driver(codec, 0.0)):
        assert _arm_and_run(drv, 1)[0][0] is State.RUNNING


def test_encoder_unwraps_both_ways():
    enc = Encoder(modulus=256)
    assert [enc.update(r) for r in (250, 5, 250, 100)] == [0, 11, 0, 106]
