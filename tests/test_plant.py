"""Plant physics: differential laws, Kim's kinematics, springs, climbing."""

from __future__ import annotations

import numpy as np
import pytest

from sim_plant import PAPER_ROBOT, DriveInput, Plant, load_network
from sim_plant.drivetrain import Drivetrain, traction
from sim_plant.geometry import GeometryModel, kim_track_speeds

# The reference's theory table (v = 50.265 mm/s)
THEORY = {0: (33.71, 58.54, 58.54), 30: (35.93, 64.61, 50.27), 60: (41.99, 66.82, 41.99)}


@pytest.mark.parametrize("mu", [0, 30, 60])
def test_kim_theory_table(mu):
    speeds = kim_track_speeds(PAPER_ROBOT.nominal_track_speed_mm_s, 137.96, 418.79, mu)
    assert speeds == pytest.approx(THEORY[mu], abs=0.006)
    assert np.mean(speeds) == pytest.approx(PAPER_ROBOT.nominal_track_speed_mm_s)


def test_nominal_speed_is_50_265():
    assert PAPER_ROBOT.nominal_track_speed_mm_s == pytest.approx(50.265, abs=5e-4)


@pytest.mark.parametrize(("name", "weights"), [
    ("three_output", (1 / 3, 1 / 3, 1 / 3)), ("cascade", (0.5, 0.25, 0.25))])
def test_differential_speed_law(name, weights):
    d = Drivetrain(PAPER_ROBOT, name)
    q = np.array([1.0, 2.0, 4.0])
    w = d.shaft_speeds(q)
    assert w[0] == pytest.approx(PAPER_ROBOT.differential_ratio * np.dot(weights, q))
    # ideal torque split: power in = power out for the differential's input torque
    torque_out = PAPER_ROBOT.differential_ratio * np.array(weights)
    assert np.dot(torque_out, w[1:]) == pytest.approx(w[0])


def test_locked_drive_forces_equal_speeds():
    d = Drivetrain(PAPER_ROBOT, "locked")
    w = d.shaft_speeds(np.array([10.0]))
    assert w[1:] == pytest.approx([1.0, 1.0, 1.0])


def test_unknown_differential():
    with pytest.raises(ValueError, match="unknown differential"):
        Drivetrain(PAPER_ROBOT, "magic")


def test_traction_curve_shape():
    scale = PAPER_ROBOT.traction_slip_scale
    assert traction(0.0, scale)[0] == 0.0
    assert traction(-0.01, scale)[0] == pytest.approx(-traction(0.01, scale)[0])
    values = [traction(s, scale)[0] for s in (0.001, 0.01, 0.1, 1.0)]
    assert values == sorted(values) and values[-1] < 1.0
    # slope matches a finite difference
    s, h = 0.004, 1e-7
    numeric = (traction(s + h, scale)[0] - traction(s - h, scale)[0]) / (2 * h)
    assert traction(s, scale)[1] == pytest.approx(numeric, rel=1e-5)


def test_compressions_straight_and_bend():
    geo = GeometryModel(PAPER_ROBOT, load_network("paper"), 0.0)
    straight = geo.at(300.0)  # vertical: no weight across the pipe
    assert straight.compression_mm == pytest.approx((1.25, 1.25, 1.25))
    u_bend = geo.at(2000.0)  # middle of the U-bend: +1.5 mm alike (weight aside)
    assert np.mean(u_bend.compression_mm) - 1.25 == pytest.approx(1.5, abs=0.1)
    assert u_bend.wall_speed_ratio == pytest.approx(
        np.array(THEORY[0]) / PAPER_ROBOT.nominal_track_speed_mm_s, abs=2e-4)


def test_worm_self_locks_on_the_vertical():
    plant = Plant(PAPER_ROBOT, load_network("paper"), 0.0, "three_output",
                  np.random.default_rng(0))
    for _ in range(100):
        plant.step(0.02, DriveInput(brake=True))
    assert abs(plant.state.position_mm - plant.start_mm) < 0.05


def test_climbs_with_open_differential():
    plant = Plant(PAPER_ROBOT, load_network("paper"), 0.0, "three_output",
                  np.random.default_rng(0))
    for _ in range(150):
        plant.step(0.02, DriveInput(brake=False, duty=0.6))
    truth = plant.truth()
    assert truth.speed_mm_s > 20.0
    assert max(abs(s) for s in truth.slip) < 0.02


def test_sensors_are_seeded():
    def readings(seed):
        plant = Plant(PAPER_ROBOT, load_network("paper"), 0.0, "three_output",
                      np.random.default_rng(seed))
        plant.step(0.02, DriveInput(brake=False, duty=0.5))
        return plant.sense()
    assert readings(3) == readings(3)
    assert readings(3) != readings(4)


def test_hard_reverse_kick_in_a_bend_recovers():
    """A full reverse duty for three periods in the U-bend, then drive again: the tracks
    return to the bend kinematics (no spurious spinning state of the differential)."""
    plant = Plant(PAPER_ROBOT, load_network("paper"), 0.0, "three_output",
                  np.random.default_rng(0))
    plant.state.position_mm = 1500.0
    for k in range(300):
        plant.step(0.02, DriveInput(brake=False, duty=-0.95 if 150 <= k < 153 else 0.45))
    truth = plant.truth()
    assert truth.speed_mm_s > 30.0
    assert max(abs(s) for s in truth.slip) < 0.01
