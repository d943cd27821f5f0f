"""The estimator's front end under faulty inputs: count spans from the alive counters,
lost, late and repeated frames, the innovation gate, and validity dropped when inputs go
silent, freeze or disagree."""

from __future__ import annotations

import math

import pytest

from dbc import Codec, E2EState
from firmware_model.estimator import EstimatorFrontEnd, _SampleClock
from hil.runners.lockstep import run_lockstep
from hil.scenario import Scenario
from hil.wiring import estimator_config_for
from sim_plant import PAPER_ROBOT
from sim_plant.network import load_network
from tests.conftest import DATA
from tests.helpers import estimation_figures

CONFIG = estimator_config_for(PAPER_ROBOT, load_network("paper"), "three_output",
                              map_matching=False)
DT = 0.02
SPEED = 50.0


def test_sample_clock_spans_lost_frames_and_counter_wraps():
    clock = _SampleClock()
    assert clock.period_of(3, 0) == 0
    assert clock.period_of(4, 1) == 1
    assert clock.period_of(6, 3) == 3  # one frame lost: two periods
    assert clock.period_of(6, 3) is None  # a repeated counter is no new sample
    # 16 periods of silence: the counter stepped by 16 = 1 (mod 15); the step count
    # resolves the wrap
    assert clock.period_of(7, 19) == 19
    # a late frame (sent in period 20, arriving in 21) keeps its own period
    assert clock.period_of(8, 21) == 20


class _Robot:
    """Frames of a robot at constant speed in straight pipe, into a front end."""

    def __init__(self, codec: Codec, front: EstimatorFrontEnd, odometer: bool = True) -> None:
        self.codec, self.front, self.odometer = codec, front, odometer
        self.e2e = E2EState()
        self.k = 0
        self.frozen_a: int | None = None

    @staticmethod
    def position(k: int) -> float:
        """3 s standstill, then the firmware's 100 mm/s^2 ramp to 50 mm/s."""
        n = max(k - 150, 0)
        ramp = min(n, 25)
        return (ramp * (ramp + 1) + SPEED / 2.0 * 2 * max(n - 25, 0)) * 2.0 * DT / 2.0

    def counts(self, k: int) -> tuple[int, int, int, int]:
        x = self.position(k)
        drive = CONFIG.drive
        track = math.floor(x / drive.sprocket_mm_per_count)
        shaft = math.floor(x * drive.differential_ratio / (drive.sprocket_diameter_mm / 2)
                           / drive.shaft_rad_per_count)
        odo = math.floor(x / CONFIG.odometer_mm_per_count)
        return track % 65536, shaft % 65536, odo % 65536, track

    def frame(self, name: str, signals: dict[str, float | int]) -> None:
        self.front.on_frame(self.codec.decode(self.codec.message(name, signals, self.e2e)))

    def cycle(self, drop: tuple[str, ...] = (), late: tuple[str, ...] = (),
              step: bool = True) -> None:
        track, shaft, odo, _ = self.counts(self.k)
        a = track if self.frozen_a is None else self.frozen_a
        frames: list[tuple[str, dict[str, float | int]]] = [
            ("PLANT_MotorEncoder", {"ShaftCount": shaft, "MotorCurrent": 0.5,
                                    "SupplyVoltage": 24.0}),
            ("PLANT_TrackEncoders", {"CountA": a, "CountB": track, "CountC": track}),
            ("PLANT_ImuGyro", {"GyroX": 0.0, "GyroY": 0.0, "GyroZ": 0.0})]
        if self.odometer:
            frames.append(("PLANT_Odometer", {"OdometerCount": odo}))
        held = []
        for name, signals in frames:
            if name in drop:
                self.codec.message(name, signals, self.e2e)  # sent, never received
            elif name in late:
                held.append(self.codec.message(name, signals, self.e2e))
            else:
                self.frame(name, signals)
        if step:  # else the firmware missed this period's deadline (its own clock)
            self.front.step(self.k * DT)
        for msg in held:  # arrives in the next period, before that period's frames
            self.front.on_frame(self.codec.decode(msg))
        self.k += 1


def _front(codec: Codec) -> EstimatorFrontEnd:
    return EstimatorFrontEnd(CONFIG, codec, DT)


def test_lost_and_late_frames_do_not_change_the_speed(codec: Codec):
    robot = _Robot(codec, _front(codec))
    for _ in range(300):
        robot.cycle()
    speeds = []
    for k in range(200):
        if k % 7 == 0:
            robot.cycle(drop=("PLANT_TrackEncoders", "PLANT_Odometer", "PLANT_MotorEncoder"))
        elif k % 11 == 0:
            robot.cycle(late=("PLANT_TrackEncoders", "PLANT_Odometer"))
        else:
            robot.cycle()
        est = robot.front.last
        assert est is not None
        speeds.append(est.speed_mm_s)
        assert all(est.slip_valid)
        assert max(abs(s) for s in est.slip) < 0.01
    assert max(abs(v - SPEED) for v in speeds) < 0.5
    assert robot.front.health.rejected["A"] == 0


def test_skipped_firmware_steps_keep_the_samples_in_time(codec: Codec):
    """On its own clock the firmware may miss deadlines (the steps fall behind the
    sender's periods) or the clocks may drift: the samples stay this step's and the
    speeds their size."""
    robot = _Robot(codec, _front(codec))
    for _ in range(300):
        robot.cycle()
    for k in range(300):
        robot.cycle(step=k % 10 != 5)  # a missed deadline every 10 periods
        est = robot.front.last
        assert est is not None
        if k % 10 != 5:
            assert all(est.slip_valid) and est.distance_valid
            assert est.speed_mm_s == pytest.approx(SPEED, abs=0.5)
    assert robot.front.health.since_accepted["A"] == 0
    est = robot.front.last
    assert est is not None
    assert est.distance_mm == pytest.approx(robot.position(robot.k - 1), abs=2.0)


def test_frozen_track_encoder_goes_invalid_within_0_2_s(codec: Codec):
    robot = _Robot(codec, _front(codec))
    for _ in range(300):
        robot.cycle()
    assert robot.front.last is not None and all(robot.front.last.slip_valid)
    robot.frozen_a = robot.counts(robot.k - 1)[0]
    invalid_after = None
    for k in range(50):
        robot.cycle()
        est = robot.front.last
        assert est is not None
        if invalid_after is None and not est.slip_valid[0]:
            invalid_after = (k + 1) * DT
    assert invalid_after is not None and invalid_after <= 0.2
    assert robot.front.last is not None
    assert not robot.front.last.slip_valid[0]
    assert robot.front.health.rejected["A"] > 0


def test_sensor_silence_goes_invalid_within_0_2_s(codec: Codec):
    robot = _Robot(codec, _front(codec))
    for _ in range(300):
        robot.cycle()
    silent = ("PLANT_TrackEncoders", "PLANT_MotorEncoder", "PLANT_Odometer", "PLANT_ImuGyro")
    for _ in range(10):  # 0.2 s
        robot.cycle(drop=silent)
    est = robot.front.last
    assert est is not None
    assert not any(est.slip_valid) and not est.common_mode_observable
    assert not est.distance_valid


@pytest.fixture(scope="module")
def drop_run():
    from dbc import load_codec
    from hil.faults.plan import load_plan

    plan = load_plan("drop5-flip1", load_codec())
    return run_lockstep(Scenario(network=DATA / "short.toml", faults=plan, seed=2))


def test_drop5_flip1_estimates_stay_honest(drop_run):
    est = estimation_figures(drop_run.report)
    assert drop_run.report.faults is not None and drop_run.report.faults.injected > 100
    assert est.false_alarms == 0
    assert all(v is not None and v < 0.01 for v in est.slip_rmse.values())
    assert est.nees_mean is not None and 0.3 <= est.nees_mean <= 3.0
    assert est.distance_error_percent is not None and abs(est.distance_error_percent) < 0.5


def test_sliding_robot_is_never_reported_valid():
    """Without wall friction the robot slides down while its tracks turn: the tracks
    and the odometer wheel disagree, and no slip may be reported valid."""
    params = PAPER_ROBOT.with_overrides({"wall_friction": "0"})
    result = run_lockstep(Scenario(params=params, time_limit_factor=0.2))
    est = estimation_figures(result.report)
    assert max(est.slip_valid_fraction.values()) == 0.0
    assert est.common_mode_observable_fraction == 0.0


def test_campaign_columns_are_the_estimators(drop_run):
    from hil.analysis.estimation import CAMPAIGN_COLUMNS, campaign_columns
    from hil.analysis.reports import EstimationFigures, NoEstimates, as_json

    est = drop_run.report.estimation
    assert isinstance(est, EstimationFigures)
    cols = campaign_columns(est)
    assert tuple(as_json(cols)) == CAMPAIGN_COLUMNS
    assert cols.estimator_distance_error_percent == est.distance_error_percent
    assert cols.slip_rmse_max == max(v for v in est.slip_rmse.values() if v is not None)
    assert cols.false_alarms == 0 and cols.nees_mean == est.nees_mean
    assert campaign_columns(NoEstimates(1, True)).slip_rmse_max is None
