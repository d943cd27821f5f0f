"""The firmware's physics checks (firmware_model/plausibility.py), driven by hand with
every sensor frame (tests/fakes.py ``Driver.tracks``): values that pass E2E but cannot
be true latch their own fault within 0.2 s."""

from __future__ import annotations

import pytest

from firmware_model import Fault, State
from firmware_model.plausibility import PlausibilityConfig
from tests.fakes import STEP, Driver, running, until_fault


@pytest.fixture
def drv(codec):
    return running(codec)


def test_consistent_sensors_latch_nothing(drv):
    assert until_fault(drv, 150) is None
    assert drv.fw.state is State.RUNNING


def test_frozen_shaft_value_is_a_stuck_sensor(drv):
    drv.frozen_shaft = drv.shaft
    took = until_fault(drv)
    assert took is not None and took <= 0.2
    assert drv.fw.fault is Fault.STUCK_SENSOR


def test_frozen_track_value_is_a_stuck_sensor(drv):
    drv.frozen_a = drv.track_counts()[0]
    took = until_fault(drv)
    assert took is not None and took <= 0.2
    assert drv.fw.fault is Fault.STUCK_SENSOR


def test_creeping_mismatch_breaks_the_speed_law(drv):
    """A sprocket that drifts from the law, gradually (no jump, never still):
    SENSOR_MISMATCH."""
    def drift(k):
        a, b, c = drv.track_offsets
        drv.track_offsets = (a + 5 * (k + 1), b, c)
    took = until_fault(drv, each=drift)
    assert took is not None and took <= 0.2
    assert drv.fw.fault is Fault.SENSOR_MISMATCH


@pytest.mark.parametrize("age", [13, 14, 15])
@pytest.mark.parametrize("message", ["PLANT_MotorEncoder", "PLANT_TrackEncoders"])
def test_replayed_old_encoder_frame_is_refused_and_latches(drv, codec, age, message):
    frame_id = codec.info(message).frame_id
    for _ in range(age):
        drv.host("NONE", 50.0)
        drv.cycle_frames(STEP)
    sent = [m for m in drv.history if m.arbitration_id == frame_id]
    drv.host("NONE", 50.0)
    drv.cycle_frames(STEP, extra=[sent[-age]])  # the frame of ``age`` cycles ago
    assert drv.fw.fault is Fault.STALE_DATA
    assert drv.fw.counters.rejected_stale == 1
    # a stream with a stale frame in it is no measurement to stop on: braked open-loop
    assert drv.fw.state is State.FAULT and drv.fw.duty == 0.0
    assert drv.decoded(drv.bus.sent, "FW_MotorCommand")[-1]["Mode"] == 0


def test_overcurrent(drv):
    drv.current = 10.0
    took = until_fault(drv)
    assert took is not None and took <= 0.06
    assert drv.fw.fault is Fault.OVERCURRENT


def test_overspeed_beyond_the_clamp(drv):
    took = until_fault(drv, 40, step=400)  # ramps to about 120 mm/s
    assert took is not None
    assert drv.fw.fault is Fault.OVERSPEED


def test_body_moving_against_the_command(codec):
    """The body goes backwards (the headway check, which would see it too, is off)."""
    drv = running(codec, plausibility=PlausibilityConfig(headway_min_mm=1e9))

    def back(k):  # the body slows at 15 mm/s a cycle, then goes backwards
        drv.odometer_offset_mm -= 0.3 * (k + 1)
    took = until_fault(drv, each=back)
    assert took is not None and took <= 0.2
    assert drv.fw.fault is Fault.REVERSE_MOTION


def test_no_headway_while_the_tracks_run_is_lost_traction(drv):
    def spin(k):  # the body slows to a standstill at 5 mm/s a cycle, the tracks run on
        drv.odometer_offset_mm -= min(0.1 * (k + 1), drv.shaft_step * 0.006136)
    took = until_fault(drv, 30, each=spin)
    assert took is not None and took <= 0.3
    assert drv.fw.fault is Fault.SLIDING


def test_motion_while_braked_is_sliding(codec):
    drv = Driver(codec)
    drv.tracks = True
    for _ in range(10):
        drv.cycle_frames(0)
    assert drv.fw.state is State.IDLE and drv.fw.fault is Fault.NONE
    for k in range(15):  # sliding down, accelerating; the tracks locked by the worm
        drv.odometer_offset_mm -= 0.05 * (k + 1)
        drv.cycle_frames(0)
    assert drv.fw.fault is Fault.SLIDING and drv.fw.state is State.FAULT


def test_free_fall_is_sliding(drv):
    drv.accel = (0.3, 0.0, 0.0)
    took = until_fault(drv)
    assert took is not None and took <= 0.08
    assert drv.fw.fault is Fault.SLIDING


def test_the_brakes_stopping_the_drive_at_once_is_not_a_stale_frame(drv):
    """Braked at once (OVERCURRENT), the worm stops the drive within a period: the
    samples that show it are genuine, not refused."""
    drv.current = 10.0
    until_fault(drv)
    assert drv.fw.fault is Fault.OVERCURRENT and drv.fw.state is State.FAULT
    rejected = drv.fw.counters.rejected
    drv.shaft_step = 0  # stopped dead
    for _ in range(5):
        drv.cycle_frames(0)
    assert drv.fw.counters.rejected == rejected
