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
BIAS = (0.0012, -0.0008)  # the gyro's cross-axis biases y and z, rad/s
NOISE = 0.002  # the gyro's noise, rad/s
#: Three standard deviations of a bias learnt from 50 samples of that noise.
LEARNT = 3.0 * NOISE / np.sqrt(50)


def _hold(est: SlipEstimator, steps: int, moving: bool, seed: int = 5) -> None:
    """``steps`` periods of a straight pipe: at standstill (a ZUPT each period) or
    driving at 50 mm/s; the gyro reads its biases plus noise."""
    rng = np.random.default_rng(seed)
    v = 50.0 if moving else 0.0
    for _ in range(steps):
        est.step(DT, Measurements(
            track_speed_mm_s=(v, v, v), shaft_speed_mm_s=v,
            gyro_yz_rad_s=(BIAS[0] + float(rng.normal(0.0, NOISE)),
                           BIAS[1] + float(rng.normal(0.0, NOISE))),
            odometer_speed_mm_s=v, standstill=not moving))


def _bias_error(est: SlipEstimator) -> float:
    *_, by, bz = est.kinematics()
    return max(abs(by - BIAS[0]), abs(bz - BIAS[1]))


def test_zupt_learns_the_gyro_bias_and_holds_slip_and_curvature():
    est = SlipEstimator(CONFIG)
    before = est.estimate(0.0)
    _hold(est, 50, moving=False)  # the 1 s hold
    after = est.estimate(1.0)
    assert _bias_error(est) < LEARNT
    assert abs(after.speed_mm_s) < 0.01  # speed pinned to zero
    assert after.distance_mm == pytest.approx(0.0, abs=0.01)
    # a biased gyro at standstill is no bend, and it tells nothing about slip
    assert after.curvature_per_mm == (0.0, 0.0) and not after.bend_valid
    assert after.slip_std == pytest.approx(before.slip_std, rel=1e-9)


def _learnt(est: SlipEstimator) -> float:
    """The fraction of the true bias vector in the estimate (1: all of it)."""
    *_, by, bz = est.kinematics()
    return float(np.dot((by, bz), BIAS) / np.dot(BIAS, BIAS))


@pytest.mark.parametrize("seed", range(5))
def test_moving_without_zupt_learns_the_bias_less(seed):
    """Driving, the gyro reads the bias plus speed times curvature: the filter puts part
    of the bias into a curvature that is not there, and learns less of the bias from the
    same 50 samples than at standstill."""
    still, moving = SlipEstimator(CONFIG), SlipEstimator(CONFIG)
    _hold(still, 50, moving=False, seed=seed)
    _hold(moving, 50, moving=True, seed=seed)
    assert _learnt(moving) < _learnt(still)
    assert still.estimate(1.0).curvature_per_mm == (0.0, 0.0)
    assert moving.estimate(1.0).curvature_per_mm != (0.0, 0.0)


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


@pytest.mark.parametrize("hold_s", [None, 0.5], ids=["default", "0.5s"])
def test_firmware_holds_armed_and_braked_for_the_calibration_time(codec, hold_s):
    drv = _driver(codec, hold_s)
    hold_cycles = round(drv.fw.config.calibration_hold_s / drv.period)
    if hold_s is not None:
        assert hold_cycles == 25
    seen = _arm_and_run(drv, hold_cycles + 10)
    assert all(s is State.ARMED and mode == 0 for s, mode in seen[:hold_cycles])
    assert seen[hold_cycles] == (State.RUNNING, 1)


def test_no_hold_without_estimator_or_with_zero_hold(codec):
    for drv in (Driver(codec), _driver(codec, 0.0)):
        assert _arm_and_run(drv, 1)[0][0] is State.RUNNING


def test_encoder_unwraps_both_ways():
    enc = Encoder(modulus=256)
    assert [enc.update(r) for r in (250, 5, 250, 100)] == [0, 11, 0, 106]


def test_the_estimator_and_the_firmware_share_one_drive_calibration():
    """Sprockets, encoders and differential law are declared once (DriveCalibration):
    a run gives the estimator the firmware's, and a configuration whose two disagree
    (a cascade estimator in a three-output firmware) is refused."""
    from dbc import load_codec
    from hil.wiring import firmware_config_from
    from inpipe.errors import ConfigError

    codec, network = load_codec(), load_network("paper")
    config = firmware_config_from(PAPER_ROBOT, codec, "cascade", estimator=estimator_config_for(
        PAPER_ROBOT, network, "cascade"))
    assert config.estimator is not None
    assert config.estimator.drive == config.calibration.drive
    assert config.calibration.drive.differential_weights == (0.5, 0.25, 0.25)
    with pytest.raises(ConfigError, match="drive calibration"):
        firmware_config_from(PAPER_ROBOT, codec, "three_output",
                             estimator=estimator_config_for(PAPER_ROBOT, network, "cascade"))
