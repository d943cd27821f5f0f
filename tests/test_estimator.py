"""The slip estimator on synthetic measurements: no slip, a slip step, a bend, and the
observability flags with and without the odometer wheel."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from dbc import Codec, E2EState
from firmware_model.estimator import (
    ESTIMATE_FRAMES,
    Estimate,
    Measurements,
    SlipEstimator,
    estimate_signals,
)
from hil.wiring import estimator_config_for
from sim_plant import PAPER_ROBOT
from sim_plant.network import load_network

#: The paper robot's calibration, as a run configures the firmware; the measurements
#: below carry white noise of 0.3 mm/s, so the filter is told independent quantisation
#: (1/6 count^2 per difference, what 0.3 mm/s is) instead of the correlated floors of
#: real counts it assumes by default.
CONFIG = dataclasses.replace(
    estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output"),
    count_quantisation_var=1.0 / 6.0, speed_model_noise_mm_s=0.1)
R_PIPE = CONFIG.pipe_inner_radius_mm
DT = 0.02


def simulate(steps: int, *, slip=lambda k: (0.0, 0.0, 0.0), kappa_per_mm=0.0,
             bend_deg=0.0, bend_from=150, odometer=True, seed=3,
             speed=50.0, ramp_walk=False, locked=False, map_prior=False,
             referenced=False) -> list[Estimate]:
    """Robot at ``speed`` (after a ramp), launched in straight pipe; from step
    ``bend_from`` the curvature ramps up over a 122 mm contact length, the bend's centre at
    ``bend_deg`` from track A. ``ramp_walk``: the ramp is flagged a joint's ramp
    (``Measurements.joint_ramp``, as the map matcher's front end does). ``locked``: every
    track runs at the fastest wall speed, the others slip (``s_i = 1 - k_i / k_max``,
    ``slip`` ignored). ``map_prior``: the map's curvature (1 % one-sigma) in the bend's
    plateau, flagged ``Measurements.speed_referenced`` with ``referenced``."""
    rng = np.random.default_rng(seed)
    est = SlipEstimator(CONFIG)
    phi = math.radians(-bend_deg)  # centre direction in the body frame
    out = []
    travelled = 0.0
    entered = None
    for k in range(steps):
        v = min(speed, 2.0 * (k + 1))
        travelled += v * DT
        if k >= bend_from and entered is None:
            entered = travelled
        kappa = 0.0 if entered is None else \
            kappa_per_mm * min(1.0, (travelled - entered) / 122.0)
        c = (kappa * math.cos(phi), kappa * math.sin(phi))
        ratios = [1.0 - R_PIPE * (c[0] * math.cos(math.radians(a))
                                  + c[1] * math.sin(math.radians(a))) for a in (0, 120, 240)]
        s = tuple(1.0 - r / max(ratios) for r in ratios) if locked else slip(k)
        prior = (kappa_per_mm, 0.01 * kappa_per_mm) \
            if map_prior and entered is not None and kappa == kappa_per_mm else None
        tracks = [ratios[j] * v / (1.0 - s[j]) + float(rng.normal(0.0, 0.3)) for j in range(3)]
        odo_ratio = 1.0 - R_PIPE * (c[0] * 0.5 + c[1] * math.sqrt(3) / 2)
        m = Measurements(
            track_speed_mm_s=(tracks[0], tracks[1], tracks[2]),
            shaft_speed_mm_s=sum(tracks) / 3.0,
            gyro_yz_rad_s=(-v * c[1] + float(rng.normal(0.0, 0.002)),
                           v * c[0] + float(rng.normal(0.0, 0.002))),
            odometer_speed_mm_s=odo_ratio * v + float(rng.normal(0.0, 0.3)) if odometer
            else None,
            joint_ramp=ramp_walk and 0.0 < kappa < kappa_per_mm,
            map_curvature=prior,
            speed_referenced=referenced and prior is not None,
        )
        est.step(DT, m)
        out.append(est.estimate(k * DT))
    return out


def test_no_slip_straight_is_valid_and_near_zero():
    run = simulate(500)
    last = run[100:]
    slips = np.array([e.slip for e in last])
    assert np.sqrt(np.mean(slips ** 2)) < 0.004
    assert all(all(e.slip_valid) and e.common_mode_observable for e in last)
    travelled = DT * sum(min(50.0, 2.0 * (k + 1)) for k in range(500))
    assert abs(run[-1].distance_mm - travelled) < 0.01 * travelled
    assert not run[-1].bend_valid


def test_slip_step_on_one_track_is_named_quickly():
    step_at = 300
    run = simulate(450, slip=lambda k: (0.0, 0.2 if k >= step_at else 0.0, 0.0))
    crossed = [k for k, e in enumerate(run) if abs(e.slip[1]) >= 0.05]
    assert crossed and step_at <= crossed[0] <= step_at + 2  # within 40 ms
    assert abs(run[-1].slip[1] - 0.2) < 0.02
    assert max(abs(e.slip[j]) for e in run for j in (0, 2)) < 0.05


def test_without_odometer_common_mode_is_not_observable_in_straight_pipe():
    run = simulate(500, odometer=False)
    last = run[-1]
    assert not last.common_mode_observable
    assert not any(last.slip_valid)
    assert min(last.slip_std) > CONFIG.valid_std
    with_wheel = simulate(500, odometer=True)[-1]
    assert max(with_wheel.slip_std) < CONFIG.valid_std < min(last.slip_std)


@pytest.mark.parametrize("mu", [0.0, 30.0, 60.0, 200.0])
def test_bend_curvature_and_orientation(mu):
    run = simulate(600, kappa_per_mm=1 / 418.79, bend_deg=mu)
    last = run[-1]
    assert last.bend_valid
    assert last.curvature_per_m == pytest.approx(1000 / 418.79, rel=0.03)
    delta = (last.bend_orientation_deg - mu + 180.0) % 360.0 - 180.0
    assert abs(delta) < 3.0
    slips = np.array([e.slip for e in run[-100:]])
    assert float(np.sqrt(np.mean(slips ** 2, axis=0)).max()) < 0.006  # no slip made up


def test_estimate_frames_round_trip(codec: Codec):
    est = simulate(100)[-1]
    e2e = E2EState()
    signals = estimate_signals(est)
    assert tuple(name for name, _ in signals) == ESTIMATE_FRAMES
    for name, values in signals:
        decoded = codec.decode(codec.message(name, values, e2e)).signals
        for key, value in values.items():
            assert decoded[key] == pytest.approx(value, abs=0.01), (name, key)
        assert codec.info(name).cycle_time_s == pytest.approx(0.02)
        assert codec.info(name).protected


def _straight_common_mode(unreferenced: bool, seed: int) -> np.ndarray:
    """Common-mode slip estimate in straight pipe without the odometer wheel, the map
    pinning the curvature to 0: three sprocket encoders counting with their own
    quantisation phases and jitter (as real encoders do), a 3 s standstill, the start
    ramp and 50 mm/s."""
    rng = np.random.default_rng(seed)
    cfg = estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output")
    est = SlipEstimator(cfg)
    mm = cfg.drive.sprocket_mm_per_count
    position, last, out = 0.0, [0, 0, 0], []
    for k in range(650):
        v = 0.0 if k < 150 else min(50.0, 2.0 * (k - 149))
        position += v * DT
        speeds = []
        for j, phase in enumerate((0.0, 0.3, 0.6)):
            count = math.floor(position / mm + phase + rng.normal(0.0, 0.2))
            speeds.append((count - last[j]) * mm / DT)
            last[j] = count
        est.step(DT, Measurements(
            track_speed_mm_s=(speeds[0], speeds[1], speeds[2]),
            shaft_speed_mm_s=sum(speeds) / 3.0,
            gyro_yz_rad_s=(float(rng.normal(0.0, 0.002)), float(rng.normal(0.0, 0.002))),
            map_curvature=None if v == 0.0 else (0.0, 2.0e-5), standstill=v == 0.0,
            straight_unreferenced=unreferenced and v > 0.0))
        out.append(float(est.ekf.x[4:7, 0].mean()))
    return np.array(out[200:])


@pytest.mark.parametrize("seed", [1, 2])
def test_straight_pipe_without_speed_reference_keeps_the_common_mode(seed):
    # the true slip is 0: with the full slip walk the filter's common mode runs off by
    # 2 % (docs/map-straight-slip-walk.md); with the straight-pipe walk it stays put
    assert np.abs(_straight_common_mode(False, seed)).max() > 0.015
    assert np.abs(_straight_common_mode(True, seed)).max() < 0.003


def _travelled(steps: int, speed: float = 50.0) -> np.ndarray:
    """The true distance after each step of :func:`simulate`."""
    return np.cumsum([min(speed, 2.0 * (k + 1)) * DT for k in range(steps)])


@pytest.mark.parametrize("seed", [3, 5])
def test_ramp_walk_keeps_the_speed_through_a_joint_without_the_wheel(seed):
    # across the 122 mm entry ramp (steps 150-272 at 50 mm/s) the curvature changes by
    # 1.3 sigma of its walk per period: a lagging curvature makes the gyro's v c read as
    # a speed error, and without the wheel nothing corrects it (docs/map-joint-ramps.md)
    kappa = 1.0 / 418.79
    truth = _travelled(280)
    grown = {}
    for ramp_walk in (False, True):
        out = simulate(280, kappa_per_mm=kappa, odometer=False, seed=seed,
                       ramp_walk=ramp_walk)
        error = np.array([e.distance_mm for e in out]) - truth
        curvature = np.array([e.curvature_per_mm[0] for e in out[160:270]])
        grown[ramp_walk] = error[272] - error[150]
        lag = float(np.abs(curvature - kappa * np.clip(
            (truth[160:270] - truth[150]) / 122.0, 0.0, 1.0)).mean())
        assert (lag < 3.0e-5) if ramp_walk else (lag > 4.5e-5)  # 1/mm, mean over the ramp
    assert abs(grown[False]) > 2.0
    assert abs(grown[True]) < 1.0


def _plateau_slip_error(referenced: bool, seed: int) -> np.ndarray:
    """Mean slip error per track over the last 6 s of a 10 s plateau of the paper's
    elbow, locked drive, no odometer wheel, the map's curvature pinning the speed."""
    out = simulate(900, kappa_per_mm=1.0 / 418.79, odometer=False, seed=seed,
                   locked=True, map_prior=True, referenced=referenced)
    ratios = [1.0 - R_PIPE / 418.79 * math.cos(math.radians(a)) for a in (0, 120, 240)]
    true = np.array([1.0 - r / max(ratios) for r in ratios])
    mean = np.array([e.slip for e in out[600:]]).mean(axis=0)
    return np.asarray(mean - true)


@pytest.mark.parametrize("seed", [1, 2])
def test_bounded_pull_keeps_a_large_slip_unbiased_where_the_speed_is_pinned(seed):
    # the inner track slips 42 % in the plateau; its full pull to zero (0.42 points per
    # period, more than its walk) shows as a common error on all three tracks, the speed too
    # high, growing as the gyro bias takes it up (docs/slip-pull-limit.md)
    full, bounded = _plateau_slip_error(False, seed), _plateau_slip_error(True, seed)
    assert np.all(full < -0.015) and full.mean() < -0.02  # -2.1 to -3.2 points
    assert np.abs(bounded).max() < 0.015 and abs(bounded.mean()) < 0.5 * abs(full.mean())
