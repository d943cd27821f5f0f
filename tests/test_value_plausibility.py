"""The value checks (firmware_model/plausibility.py, docs/value-plausibility.md), driven
by hand with forged valid frames (CRC and alive counter right: tests/fakes.py
``Driver``): supply voltage, IMU, spring compressions and the odometer against the
tracks each latch their own fault; sensors that agree latch nothing."""

from __future__ import annotations

import math

import pytest

from firmware_model import Fault, State
from firmware_model.firmware import BRAKE_AT_ONCE
from firmware_model.plausibility import PlausibilityConfig
from hil.wiring import calibration_from, estimator_config_for
from sim_plant import PAPER_ROBOT, load_network
from tests.fakes import Driver, running, until_fault

PRELOAD = PAPER_ROBOT.spring_preload_mm
#: m g / k: the body's offset the weight gives, as a compression (0.943 mm).
WEIGHT_MM = PAPER_ROBOT.mass_kg * 9.80665 / PAPER_ROBOT.module_stiffness_n_per_mm
#: Two spring samples (100 ms frames) after the first bad one, which can come up to a
#: control period after the change.
SPRING_SAMPLES_S = 0.22


def with_imu_and_springs(drv: Driver) -> Driver:
    """Climbing (g along the body's x): no turn, every module at its preload."""
    drv.gyro = (0.0005, -0.001, 0.002)
    drv.springs = (PRELOAD, PRELOAD, PRELOAD)
    return drv


@pytest.fixture
def drv(codec):
    return with_imu_and_springs(running(codec))


@pytest.fixture
def mapped(codec):
    """Firmware with the estimator and the paper's map, at the start of its first
    straight (550 mm, vertical), no calibration hold."""
    estimator = estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output")
    return with_imu_and_springs(running(codec, estimator=estimator, calibration_hold_s=0.0))


def test_sensors_that_agree_latch_nothing(drv, mapped):
    for d in (drv, mapped):
        assert until_fault(d, 150) is None
        margins = d.fw.plausibility.margins
        assert {"supply_low", "supply_high", "supply_step", "accel_high", "gyro_rate",
                "spring_high", "spring_low", "spring_mean", "spring_balance",
                "odometer_ahead"} <= set(margins)
        assert all(m.ratio < 1.0 for m in margins.values()), margins


def stopped_by(drv: Driver, fault: Fault, within_s: float, **kw) -> None:
    took = until_fault(drv, **kw)
    assert drv.fw.fault is fault
    assert took is not None and took <= within_s + 1e-9, took
    assert drv.fw.state is (State.FAULT if fault in BRAKE_AT_ONCE else State.STOPPING)


@pytest.mark.parametrize("volts", [0.0, 51.0, 21.0])
def test_supply_stepping_away_latches_at_once(drv, volts):
    """0 V, 51 V, and a 3 V step inside the band: no battery steps that fast."""
    drv.supply_v = volts
    stopped_by(drv, Fault.SUPPLY_VOLTAGE, 0.02)


def test_supply_sagging_out_of_its_band_latches(drv):
    def sag(k):  # -0.6 V a sample: a plausible rate, out of the band (18 V) at k = 10
        drv.supply_v = 24.0 - 0.6 * (k + 1)
    took = until_fault(drv, 30, each=sag)
    assert drv.fw.fault is Fault.SUPPLY_VOLTAGE
    assert took is not None and 0.2 <= took <= 0.26


def test_acceleration_far_above_g_latches(drv):
    drv.accel = (32.0, 0.0, 0.0)
    stopped_by(drv, Fault.IMU_IMPLAUSIBLE, 0.06)


def test_turn_rate_no_bend_allows_latches(drv):
    """Without the map: beyond the speed over the tightest bend the modules can take."""
    drv.gyro = (0.0, 0.0, 3.2)
    stopped_by(drv, Fault.IMU_IMPLAUSIBLE, 0.06)


def test_turn_rate_in_mapped_straight_pipe_latches(drv, mapped):
    """0.3 rad/s: below the bound without a map (about 0.56 rad/s at 49 mm/s), but the
    map has straight pipe here."""
    for d in (drv, mapped):
        d.gyro = (0.0, 0.3, 0.0)
    assert until_fault(drv, 50) is None
    stopped_by(mapped, Fault.IMU_IMPLAUSIBLE, 0.06)


@pytest.mark.parametrize("springs", [(20.0, PRELOAD, PRELOAD), (0.0, PRELOAD, PRELOAD),
                                     (PRELOAD + 0.5, PRELOAD, PRELOAD)])
def test_springs_the_pipe_does_not_give_latch(drv, springs):
    """Beyond the travel, no contact, one module pressed alone (the forces do not
    balance): two samples (0.2 s)."""
    drv.springs = springs
    stopped_by(drv, Fault.SPRING_IMPLAUSIBLE, SPRING_SAMPLES_S)


def test_springs_pressed_in_mapped_straight_pipe_latch(drv, mapped):
    """All three 0.5 mm beyond the preload: a bend could do that (without the map the
    tightest one allows 4.9 mm more), but the map has straight pipe here, where the
    pipe's radius gives the preload."""
    for d in (drv, mapped):
        d.springs = (PRELOAD + 0.5, PRELOAD + 0.5, PRELOAD + 0.5)
    assert until_fault(drv, 50) is None
    stopped_by(mapped, Fault.SPRING_IMPLAUSIBLE, SPRING_SAMPLES_S)


def test_springs_balancing_the_weight_are_plausible(drv):
    """Lying in horizontal pipe (g along the body's z): the body sinks by m g / (1.5 k),
    the compressions are mean + 2/3 u_i . (sum c u) with sum c u = -(m / k) f_yz."""
    drv.accel = (0.0, 0.0, 9.80665)
    side = 2.0 / 3.0 * math.sin(math.radians(120.0)) * WEIGHT_MM
    drv.springs = (PRELOAD, PRELOAD - side, PRELOAD + side)
    assert until_fault(drv, 50) is None
    drv.accel = (9.80665, 0.0, 0.0)  # the same compressions while climbing: unbalanced
    stopped_by(drv, Fault.SPRING_IMPLAUSIBLE, SPRING_SAMPLES_S)


def test_odometer_jumping_ahead_of_the_tracks_latches(mapped):
    """4 mm at once (200 mm/s for one sample: inside the odometer's jump limit), in
    mapped straight pipe."""
    mapped.odometer_offset_mm = 4.0
    stopped_by(mapped, Fault.ODOMETER_MISMATCH, 0.12)


@pytest.mark.parametrize(("map_matching", "error"), [(True, 0.1), (False, 0.15)])
def test_odometer_scale_error_latches(codec, map_matching, error):
    """The wheel reads 10 % long from now on in mapped straight pipe; without the map
    15 %: there the gyro's turn rate says how little bend there is (its noise floor
    allows the wheel 7 % at 49 mm/s)."""
    estimator = estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output",
                                     map_matching)
    drv = with_imu_and_springs(running(codec, estimator=estimator, calibration_hold_s=0.0))

    def scale(k):
        drv.odometer_offset_mm += error * drv.shaft_step * \
            drv.fw.plausibility.shaft.mm_per_count
    took = until_fault(drv, 150, each=scale)
    assert drv.fw.fault is Fault.ODOMETER_MISMATCH
    assert took is not None and took <= 1.2


def test_odometer_behind_the_tracks_is_slip_not_a_mismatch(mapped):
    def slip(k):  # 10 % slip: the wheel (the body) makes 90 % of the tracks' travel
        mapped.odometer_offset_mm -= 0.1 * mapped.shaft_step * \
            mapped.fw.plausibility.shaft.mm_per_count
    assert until_fault(mapped, 150, each=slip) is None


def test_value_check_faults_and_their_stop():
    assert {Fault.SPRING_IMPLAUSIBLE, Fault.ODOMETER_MISMATCH} <= BRAKE_AT_ONCE
    assert not {Fault.SUPPLY_VOLTAGE, Fault.IMU_IMPLAUSIBLE} & BRAKE_AT_ONCE


def test_tightest_bend_from_the_modules_travel():
    springs = calibration_from(PAPER_ROBOT).springs
    assert springs is not None
    # L_c^2 / (8 (max - preload)) = 122^2 / (8 x 14.75)
    assert springs.min_bend_radius_mm == pytest.approx(126.14, abs=0.01)
    assert springs.weight_compression_mm == pytest.approx(WEIGHT_MM)


@pytest.mark.parametrize("field, value", [("supply_low_fraction", 1.1),
                                          ("supply_step_v", 0.0), ("gyro_samples", 0),
                                          ("odometer_fraction", -0.1),
                                          ("spring_balance_tolerance_mm", math.nan)])
def test_bad_thresholds_are_refused(field, value):
    with pytest.raises(ValueError, match=field.split("_fraction")[0]):
        PlausibilityConfig(**{field: value})


def test_fault_free_run_latches_nothing(short_run):
    """The short network in lockstep (the golden log's run): every rule judged, none
    reached its bound."""
    fw = short_run.result.firmware
    assert short_run.result.report.outcome == "completed" and fw.fault is Fault.NONE
    margins = fw.plausibility.margins
    assert len(margins) == 10
    assert all(m.ratio < 1.0 for m in margins.values()), margins
